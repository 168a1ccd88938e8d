"""A dataset's camera intrinsics: camera_calibration's YAML beside a 7-Scenes folder (what ``eposenet-synth``
writes and camera_info_manager reads), else 7-Scenes' published calibration for its 640x480 frames
(fx = fy = 585, principal point (320, 240)); other formats need them given (``--intrinsics``)."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import yaml

from ..runtime.intrinsics import CameraIntrinsics
from .datasets.base import PoseDataset, SubsetDataset
from .datasets.seven_scenes import SevenScenesDataset

CALIBRATION_FILE = "camera_info.yaml"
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


def dataset_intrinsics(dataset: PoseDataset) -> Optional[CameraIntrinsics]:
    """The intrinsics the dataset records or is published with, or None when it says nothing of them."""
    while isinstance(dataset, SubsetDataset):
        dataset = dataset.base
    if not isinstance(dataset, SevenScenesDataset):
        return None
    calibration = dataset.scene / CALIBRATION_FILE
    if calibration.is_file():
        return read_calibration_yaml(calibration)
    return SEVEN_SCENES
