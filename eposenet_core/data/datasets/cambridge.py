"""Cambridge Landmarks scene folders: dataset_train.txt / dataset_test.txt with `path X Y Z W P Q R`."""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Dict

import numpy as np

from ... import geometry
from .base import PoseDataset, read_rgb

SPLIT_FILES = {"train": "dataset_train.txt", "test": "dataset_test.txt"}
HEADER_LINES = 3
MAX_ABS_COORDINATE = 1e4
LOG = logging.getLogger(__name__)


class CambridgeDataset(PoseDataset):
    """XYZ is the camera centre; WPQR is the world-to-camera rotation, converted to camera-to-world.

    Rows with non-finite values or a coordinate beyond 1e4 (the dataset's
    known outliers) are skipped, and the count is logged as a warning.
    """

    def __init__(self, scene: Path, split: str = "train"):
        if split not in SPLIT_FILES:
            raise ValueError(f"Cambridge split must be one of {sorted(SPLIT_FILES)}, got '{split}'")
        self.scene = Path(scene)
        self.split = split
        listing = self.scene / SPLIT_FILES[split]
        if not listing.is_file():
            raise FileNotFoundError(f"{listing} not found (is {scene} a Cambridge Landmarks scene folder?)")
        self.images, positions, quats = [], [], []
        self.skipped = 0
        for number, line in enumerate(listing.read_text().splitlines()[HEADER_LINES:], HEADER_LINES + 1):
            fields = line.split()
            if not fields:
                continue
            if len(fields) != 8:
                raise ValueError(f"{listing}:{number}: expected 'path X Y Z W P Q R', got '{line}'")
            values = np.array([float(v) for v in fields[1:]])
            if not np.all(np.isfinite(values)) or np.any(np.abs(values[:3]) > MAX_ABS_COORDINATE) \
                    or np.linalg.norm(values[3:]) == 0:
                self.skipped += 1
                continue
            t, q = geometry.pose_from_cambridge(values[:3], values[3:])
            positions.append(t)
            quats.append(q)
            self.images.append(self.scene / fields[0])
        if self.skipped:
            LOG.warning("%s: skipped %d rows with non-finite or out-of-range poses", listing, self.skipped)
        self.positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        self.quaternions = np.asarray(quats, dtype=np.float64).reshape(-1, 4)
        # frames live in one folder per recording (seq1/frame00001.png)
        folders = [str(path.relative_to(self.scene).parent) for path in self.images]
        self.sequence_ids = np.unique(folders, return_inverse=True)[1].astype(np.int64).reshape(-1)

    def load_image(self, index: int) -> np.ndarray:
        return read_rgb(self.images[index])

    def summary(self) -> Dict:
        return {"format": "cambridge", "path": str(self.scene), "split": self.split,
                "frames": len(self), "skipped_rows": self.skipped}
