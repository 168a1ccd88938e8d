"""Microsoft 7-Scenes scene folders: TrainSplit.txt / TestSplit.txt list `sequenceK` -> seq-0K/."""
from __future__ import annotations

import re
from pathlib import Path
from typing import Dict

import cv2
import numpy as np

from ... import geometry
from .base import PoseDataset, read_rgb

CALIBRATION_FILE = "camera_info.yaml"  # the camera's calibration beside a scene folder (camera_calibration's YAML)
INVALID_DEPTH_MM = 65535  # 7-Scenes' (and the worlds') value where the depth camera saw nothing
SPLIT_FILES = {"train": "TrainSplit.txt", "test": "TestSplit.txt"}


def sequence_folders(scene: Path, split: str):
    """Folders seq-0K named by the split file's `sequenceK` lines."""
    split_file = scene / SPLIT_FILES[split]
    if not split_file.is_file():
        raise FileNotFoundError(f"{split_file} not found (is {scene} a 7-Scenes scene folder?)")
    folders = []
    for line in split_file.read_text().split():
        match = re.fullmatch(r"sequence(\d+)", line.strip())
        if not match:
            raise ValueError(f"{split_file}: unexpected line '{line}' (expected sequenceK)")
        folders.append(scene / f"seq-{int(match.group(1)):02d}")
    return folders


class SevenScenesDataset(PoseDataset):
    """Frames frame-XXXXXX.color.png with 4x4 camera-to-world frame-XXXXXX.pose.txt."""

    def __init__(self, scene: Path, split: str = "train"):
        if split not in SPLIT_FILES:
            raise ValueError(f"7-Scenes split must be one of {sorted(SPLIT_FILES)}, got '{split}'")
        self.scene = Path(scene)
        self.split = split
        self.images = []
        positions, quats, sequences = [], [], []
        for number, folder in enumerate(sequence_folders(self.scene, split)):
            poses = sorted(folder.glob("frame-*.pose.txt"))
            if not poses:
                raise FileNotFoundError(f"{folder}: no frame-*.pose.txt files")
            for pose_file in poses:
                t, q = geometry.pose_from_7scenes(np.loadtxt(pose_file))
                positions.append(t)
                quats.append(q)
                sequences.append(number)
                self.images.append(pose_file.with_name(pose_file.name.replace(".pose.txt", ".color.png")))
        self.positions = np.asarray(positions, dtype=np.float64)
        self.quaternions = np.asarray(quats, dtype=np.float64)
        self.sequence_ids = np.asarray(sequences, dtype=np.int64)

    def load_image(self, index: int) -> np.ndarray:
        return read_rgb(self.images[index])

    def has_depth(self) -> bool:
        """Whether the first frame has a ``.depth.png`` beside it (7-Scenes and the camera-like worlds do)."""
        return bool(self.images) and self.depth_path(0).is_file()

    def depth_registered(self) -> bool:
        """Depth beside a camera_calibration file (``eposenet-synth``'s renders, registered to their colour
        images); Microsoft's own 7-Scenes ships no such file, and its Kinect depth is not registered."""
        return self.has_depth() and (self.scene / CALIBRATION_FILE).is_file()

    def depth_path(self, index: int) -> Path:
        return self.images[index].with_name(self.images[index].name.replace(".color.png", ".depth.png"))

    def load_depth(self, index: int) -> np.ndarray:
        """Depth [m] (float32, NaN where the sensor saw nothing: 0 or 65535 mm) of one frame, as its
        ``.depth.png`` stores it: uint16 millimetres along the optical axis."""
        path = self.depth_path(index)
        depth = cv2.imread(str(path), cv2.IMREAD_ANYDEPTH)
        if depth is None or depth.dtype != np.uint16:
            raise ValueError(f"{path}: not a 16-bit depth image")
        metres = depth.astype(np.float32) / 1000.0
        metres[(depth == 0) | (depth == INVALID_DEPTH_MM)] = np.nan
        return metres

    def summary(self) -> Dict:
        return {"format": "7scenes", "path": str(self.scene), "split": self.split, "frames": len(self)}
