"""Choose the loader from what is at a path: nothing means the synthetic scene."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence, Tuple

from ..bags import is_bag
from ...runtime.mounting import Mounting
from ..synthetic_scene import SyntheticSpec
from .bag import BagDataset
from .base import PoseDataset
from .cambridge import CambridgeDataset
from .seven_scenes import SevenScenesDataset
from .synthetic import SyntheticDataset


@dataclass
class DatasetOptions:
    """Loader options the CLIs expose: bag topics and pairing gap, synthetic scene settings."""

    image_topic: Optional[str] = None
    pose_topic: Optional[str] = None
    max_gap_s: float = 0.1
    synthetic: SyntheticSpec = field(default_factory=SyntheticSpec)
    # ground truth of the robot base (or a mocap body): the camera's pose in that frame, [x, y, z, qx, qy, qz, qw]
    camera_mounting: Optional[Sequence[float]] = None
    pose_tf: Optional[Tuple[str, str]] = None  # (WORLD, CHILD): ground truth from the bag's TF instead of a topic


def detect_format(path: Optional[Path]) -> str:
    """'synthetic', '7scenes', 'cambridge' or 'bag'; a ValueError names what was expected."""
    if path is None:
        return "synthetic"
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file or folder")
    if path.is_dir() and any((path / name).is_file() for name in ("TrainSplit.txt", "TestSplit.txt")):
        return "7scenes"  # a test recording alone (eposenet-synth --splits test) has only TestSplit.txt
    if path.is_dir() and (path / "dataset_train.txt").is_file():
        return "cambridge"
    if is_bag(path):
        return "bag"
    raise ValueError(f"{path}: not a 7-Scenes scene (TrainSplit.txt or TestSplit.txt), a Cambridge scene "
                     "(dataset_train.txt) or a rosbag2 MCAP bag (metadata.yaml or .mcap)")


def open_dataset(path: Optional[Path], split: str = "train",
                 options: DatasetOptions = DatasetOptions()) -> PoseDataset:
    """The dataset at ``path`` (split 'train' or 'test'; a bag is one recording and ignores it)."""
    mounting = Mounting.from_parameter(options.camera_mounting)
    dataset = load_format(detect_format(path), path, split, options)
    if mounting is not None:  # the model always learns the camera pose
        dataset.positions, dataset.quaternions = mounting.camera_poses(dataset.positions, dataset.quaternions)
    return dataset


def load_format(kind: str, path: Optional[Path], split: str, options: DatasetOptions) -> PoseDataset:
    """The loader of format ``kind`` (see :func:`detect_format`) on ``path``."""
    if kind == "synthetic":
        return SyntheticDataset(options.synthetic, split)
    if kind == "7scenes":
        return SevenScenesDataset(path, split)
    if kind == "cambridge":
        return CambridgeDataset(path, split)
    return BagDataset(path, options.image_topic, options.pose_topic, options.max_gap_s, options.pose_tf)
