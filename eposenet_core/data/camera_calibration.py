"""A dataset's camera intrinsics: a bag's CameraInfo beside its image topic, camera_calibration's YAML beside a
7-Scenes folder (what ``eposenet-synth`` writes and camera_info_manager reads), else 7-Scenes' published
calibration for its 640x480 frames (fx = fy = 585, principal point (320, 240)); Cambridge needs them given
(``--intrinsics``)."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import yaml

from ..runtime.intrinsics import CameraIntrinsics
from .bags import read_messages, topic_types
from .datasets.bag import BagDataset
from .datasets.base import PoseDataset, SubsetDataset
from .datasets.seven_scenes import CALIBRATION_FILE, SevenScenesDataset

SEVEN_SCENES = CameraIntrinsics(640, 480, 585.0, 585.0, 320.0, 240.0)


def read_calibration_yaml(path: Path) -> CameraIntrinsics:
    """Intrinsics from camera_calibration's YAML (image_width, camera_matrix, distortion_coefficients)."""
    try:
        fields = yaml.safe_load(Path(path).read_text())
        if fields.get("distortion_model", "plumb_bob") not in ("plumb_bob", ""):
            raise ValueError(f"distortion model '{fields['distortion_model']}'; plumb_bob is the one supported")
        return CameraIntrinsics.from_camera_info({"width": fields["image_width"], "height": fields["image_height"],
                                                  "k": fields["camera_matrix"]["data"],
                                                  "d": fields["distortion_coefficients"]["data"]})
    except (OSError, yaml.YAMLError, AttributeError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: not a camera calibration file ({str(exc).splitlines()[0][:120]})") from None


def camera_info_topic(image_topic: str) -> str:
    """image_transport's camera_info beside an image topic (``/camera/image_raw[/compressed]`` ->
    ``/camera/camera_info``)."""
    base = image_topic[:-len("/compressed")] if image_topic.endswith("/compressed") else image_topic
    return base.rsplit("/", 1)[0] + "/camera_info"


def bag_intrinsics(bag: BagDataset) -> Optional[CameraIntrinsics]:
    """The first CameraInfo beside the bag's image topic, or None when the bag has none."""
    topic = camera_info_topic(bag.image_topic)
    if topic not in topic_types(bag.bag):
        return None
    for item in read_messages(bag.bag, [topic]):
        info = item.message
        if info.distortion_model not in ("plumb_bob", ""):
            raise ValueError(f"{bag.bag}: {topic} has distortion model '{info.distortion_model}'; plumb_bob is "
                             "the one supported")
        return CameraIntrinsics.from_camera_info({"width": info.width, "height": info.height, "k": list(info.k),
                                                  "d": list(info.d)})
    return None


def dataset_intrinsics(dataset: PoseDataset) -> Optional[CameraIntrinsics]:
    """The intrinsics the dataset records or is published with, or None when it says nothing of them."""
    while isinstance(dataset, SubsetDataset):
        dataset = dataset.base
    if isinstance(dataset, BagDataset):
        return bag_intrinsics(dataset)
    if not isinstance(dataset, SevenScenesDataset):
        return None
    calibration = dataset.scene / CALIBRATION_FILE
    if calibration.is_file():
        return read_calibration_yaml(calibration)
    return SEVEN_SCENES
