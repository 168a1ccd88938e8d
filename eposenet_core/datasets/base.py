"""The dataset interface every loader implements."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Optional

import numpy as np


@dataclass
class PosedFrame:
    """One RGB uint8 image (H, W, 3) with its camera-to-world pose and, for bags, its stamp."""

    image: np.ndarray
    position: np.ndarray
    quaternion: np.ndarray
    stamp_ns: Optional[int] = None


class PoseDataset:
    """A sequence of posed frames whose poses are known without loading the images.

    Subclasses fill ``positions`` [N,3] and ``quaternions`` [N,4] and implement
    :meth:`load_image`. ``summary`` describes the data for model metadata.
    """

    positions: np.ndarray
    quaternions: np.ndarray
    stamps_ns: Optional[np.ndarray] = None

    def __len__(self) -> int:
        return len(self.positions)

    def load_image(self, index: int) -> np.ndarray:
        raise NotImplementedError

    def __getitem__(self, index: int) -> PosedFrame:
        if not 0 <= index < len(self):
            raise IndexError(index)
        stamp = None if self.stamps_ns is None else int(self.stamps_ns[index])
        return PosedFrame(self.load_image(index), self.positions[index], self.quaternions[index], stamp)

    def summary(self) -> Dict:
        return {"format": type(self).__name__, "frames": len(self)}


class SubsetDataset(PoseDataset):
    """The frames of ``base`` at ``indices``, in that order."""

    def __init__(self, base: PoseDataset, indices: np.ndarray):
        self.base = base
        self.indices = np.asarray(indices, dtype=np.int64)
        self.positions = base.positions[self.indices]
        self.quaternions = base.quaternions[self.indices]
        self.stamps_ns = None if base.stamps_ns is None else base.stamps_ns[self.indices]

    def load_image(self, index: int) -> np.ndarray:
        return self.base.load_image(int(self.indices[index]))

    def summary(self) -> Dict:
        return {**self.base.summary(), "frames": len(self)}


def read_rgb(path) -> np.ndarray:
    """Read an image file as RGB uint8, with an error naming the file when it cannot be read."""
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise FileNotFoundError(f"cannot read image {path}")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
