"""Ground truth from a bag's /tf and /tf_static (a mocap body's moving link, then a static mounting), read by
the bag loader and the trainer."""
import numpy as np
import pytest

from cli_harness import run_command
from tiny_runs import TINY_ARGS

from eposenet_core import geometry
from eposenet_core.data.bags import BagError, BagWriter, header
from eposenet_core.data.datasets import DatasetOptions, open_dataset
from eposenet_core.data.image_codec import encode_image

MS = 1_000_000
IMAGE_MS = list(range(0, 600, 25))  # 24 frames at 40 Hz
TF_MS = list(range(0, 650, 100))  # the mocap body at 10 Hz: most frames fall between two of its transforms
RIG_TO_CAMERA = (np.array([0.1, -0.05, 0.3]), geometry.quaternion_from_axis_angle(np.array([1.0, 0.0, 0.0]),
                                                                                  -np.pi / 2))


def rig_pose(t_ms):
    """The body moves along a line and turns about z at constant rates, so interpolation is exact."""
    yaw = 0.8 * t_ms / 1000
    return np.array([1.0 + 2.0 * t_ms / 1000, 0.5, 0.2]), geometry.quaternion_from_axis_angle(
        np.array([0.0, 0.0, 1.0]), yaw)


def transform(t_ms, parent, child, position, quaternion_wxyz):
    w, x, y, z = (float(v) for v in quaternion_wxyz)
    return {"header": header(t_ms * MS, parent), "child_frame_id": child,
            "transform": {"translation": dict(zip("xyz", (float(v) for v in position))),
                          "rotation": {"x": x, "y": y, "z": z, "w": w}}}


@pytest.fixture(scope="module")
def tf_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("tf") / "bag"
    rng = np.random.default_rng(4)
    with BagWriter(path) as writer:
        writer.write("/tf_static", "tf2_msgs/TFMessage", {"transforms": [
            transform(0, "rig", "camera", *RIG_TO_CAMERA), transform(0, "odom", "base_link", [0, 0, 0], [1, 0, 0, 0])]},
            0)
        for t in TF_MS:
            writer.write("/tf", "tf2_msgs/TFMessage", {"transforms": [transform(t, "/world", "rig", *rig_pose(t))]},
                         t * MS)
        for t in IMAGE_MS:
            image = rng.integers(0, 256, (24, 40, 3), dtype=np.uint8)
            message = {"header": header(t * MS, "camera"), "height": 24, "width": 40, "encoding": "rgb8",
                       "is_bigendian": 0, "step": 120, "data": encode_image(image)}
            writer.write("/cam", "sensor_msgs/Image", message, t * MS)
    return path


def camera_matrices(t_ms):
    return [geometry.pose_to_matrix(*rig_pose(t)) @ geometry.pose_to_matrix(*RIG_TO_CAMERA) for t in t_ms]


def test_the_pose_is_chained_through_the_static_mounting_and_interpolated_at_each_image(tf_bag):
    data = open_dataset(tf_bag, options=DatasetOptions(pose_tf=("world", "camera")))
    assert len(data) == len(IMAGE_MS) and data.stamps_ns.tolist() == [t * MS for t in IMAGE_MS]
    got = [geometry.pose_to_matrix(p, q) for p, q in zip(data.positions, data.quaternions)]
    assert np.abs(np.array(got) - np.array(camera_matrices(IMAGE_MS))).max() < 1e-9
    body = open_dataset(tf_bag, options=DatasetOptions(pose_tf=("world", "rig")))  # the mounting left out
    assert np.abs(body.positions - data.positions).max() > 0.1
    back = open_dataset(tf_bag, options=DatasetOptions(pose_tf=("camera", "world")))  # the other way round
    assert np.allclose(geometry.pose_to_matrix(back.positions[3], back.quaternions[3]), np.linalg.inv(got[3]))


def test_a_frame_the_tf_lacks_or_cannot_reach_is_one_line_naming_the_frames(tf_bag, tmp_path):
    with pytest.raises(BagError, match=r"frame 'mocap' is not in the bag's TF \(frames: base_link, camera, odom, "
                                       r"rig, world\)"):
        open_dataset(tf_bag, options=DatasetOptions(pose_tf=("world", "mocap")))
    with pytest.raises(BagError, match="'world' and 'base_link' are not connected"):
        open_dataset(tf_bag, options=DatasetOptions(pose_tf=("world", "base_link")))
    result = run_command("train", [str(tf_bag), "--pose-tf", "map", "camera", "--out", str(tmp_path / "run"),
                                   *TINY_ARGS])
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert [line for line in result.stderr.splitlines() if "error" in line] == [
        "eposenet-train: error: frame 'map' is not in the bag's TF (frames: base_link, camera, odom, rig, world)"]


def test_the_trainer_trains_on_tf_ground_truth(tf_bag, tmp_path):
    result = run_command("train", [str(tf_bag), "--pose-tf", "world", "camera", "--epochs", "1", "--out",
                                   str(tmp_path / "run"), *TINY_ARGS])
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "run" / "last.ckpt").exists()
