"""Depth images from a bag: the rendered depth a world bag carries decodes to the 7-Scenes folder's of the
same frames, frames pair with their own depth by stamp, and a map placed by it is built from depth."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from eposenet_core.data.bags import BagError
from eposenet_core.data.datasets.bag import BagDataset
from eposenet_core.data.datasets.seven_scenes import SevenScenesDataset
from eposenet_core.data.image_codec import ImageDecodeError, decode_depth

FRAMES = 3
DEPTH_TOPIC = "/camera/aligned_depth_to_color/image_raw"


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """The room world's first mapping frames at 160x120, as a bag with depth and as a 7-Scenes folder."""
    from eposenet_core.commands.synth import cli

    out = tmp_path_factory.mktemp("depth")
    common = ["--world", "room", "--width", "160", "--max-frames", str(FRAMES), "--splits", "mapping", "--quiet",
              "--no-motion-blur", "--rate", "2"]
    assert cli([str(out / "bags"), "--format", "mcap", "--depth", *common]) == 0
    assert cli([str(out / "plain"), "--format", "mcap", *common]) == 0
    assert cli([str(out / "scene"), "--format", "7scenes", *common]) == 0
    return out


def test_a_bags_depth_is_the_rendered_depth_of_each_frame(recorded):
    bag = BagDataset(recorded / "bags" / "train", image_topic="/camera/image_raw")
    assert not bag.has_depth()
    bag.use_depth(DEPTH_TOPIC)
    scene = SevenScenesDataset(recorded / "scene", "train")
    assert bag.has_depth() and len(bag) == len(scene) == FRAMES
    for i in range(FRAMES):
        depth, expected = bag.load_depth(i), scene.load_depth(i)
        assert depth.shape == (120, 160) and np.array_equal(np.isnan(depth), np.isnan(expected))
        assert np.nanmax(np.abs(depth - expected)) < 1e-6
    assert np.nanmax(np.abs(bag.load_depth(1) - scene.load_depth(0))) > 0.01  # another frame's depth differs
    assert bag.summary()["depth_topic"] == DEPTH_TOPIC


def test_a_map_built_from_a_bag_places_its_points_by_depth(recorded):
    from eposenet_core.data.camera_calibration import dataset_intrinsics
    from eposenet_core.evaluation.map_building import build_map

    bag = BagDataset(recorded / "bags" / "train", image_topic="/camera/image_raw")
    bag.use_depth(DEPTH_TOPIC)
    lmap = build_map(bag, bag.positions, bag.quaternions, dataset_intrinsics(bag))
    assert lmap.metadata["placement"] == "depth" and len(lmap.points) > 0


def test_depth_topics_that_cannot_serve_are_refused_in_one_line(recorded):
    with pytest.raises(BagError, match="depth topic '/camera/aligned_depth_to_color/image_raw' is not in the bag"):
        BagDataset(recorded / "plain" / "train").use_depth(DEPTH_TOPIC)
    with pytest.raises(BagError, match="has type geometry_msgs/msg/PoseStamped"):
        BagDataset(recorded / "plain" / "train").use_depth("/ground_truth/pose")
    with pytest.raises(BagError, match="cannot choose the image topic"):
        BagDataset(recorded / "bags" / "train")  # two Image topics: the user names the colour one


def test_depth_encodings_decode_to_metres_with_nan_where_there_is_none():
    millimetres = np.array([[0, 1500], [65535, 250]], "<u2")
    raw = SimpleNamespace(encoding="16UC1", width=2, height=2, step=4, is_bigendian=0, data=millimetres.tobytes())
    assert np.allclose(decode_depth(raw), [[np.nan, 1.5], [np.nan, 0.25]], equal_nan=True)
    metres = np.array([[1.25, np.inf], [0.0, 2.0]], "<f4")
    floats = SimpleNamespace(encoding="32FC1", width=2, height=2, step=8, is_bigendian=0, data=metres.tobytes())
    assert np.allclose(decode_depth(floats), [[1.25, np.nan], [np.nan, 2.0]], equal_nan=True)
    with pytest.raises(ImageDecodeError, match="depth encoding 'rgb8'"):
        decode_depth(SimpleNamespace(encoding="rgb8", width=2, height=2, step=6, is_bigendian=0, data=b"\0" * 12))
