"""What a robot meets that its training bag never showed, applied to any dataset's frames: named shifts.

``ShiftedDataset(dataset, "lighting")`` gives the same frames and poses with
the image changed the way the shift's name says, the same way every time a
frame is loaded (seeded by the frame's index), so a benchmark can ask how the
error and the predicted sigma change (bench/uncertainty.py):

- ``lighting``: exposure down to 45-70% and a light falling off across the
  frame from a random side, as from another lamp position;
- ``occluders``: one to three boxes of flat colour or noise in front of the
  camera, covering about 10-35% of the frame, as people or objects passing;
- ``blur``: motion blur along a random direction over 5-9% of the width.

The fourth shift the uncertainty benchmark uses, an unseen scene, is another
synthetic scene seed, not an image change.
"""
from __future__ import annotations

from typing import Callable, Dict, Iterator

import cv2
import numpy as np

from .datasets.base import PoseDataset


def _lighting(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    h, w = rgb.shape[:2]
    angle = rng.uniform(0, 2 * np.pi)
    y, x = np.mgrid[0:h, 0:w]
    ramp = ((x / max(w - 1, 1) - 0.5) * np.cos(angle) + (y / max(h - 1, 1) - 0.5) * np.sin(angle)) + 0.5
    light = rng.uniform(0.45, 0.7) * (0.5 + ramp)  # 0.3x to 1.7x of the lowered exposure across the frame
    return np.clip(rgb * light[..., None], 0, 255).astype(np.uint8)


def _occluders(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    out = rgb.copy()
    h, w = rgb.shape[:2]
    for _ in range(rng.integers(1, 4)):
        bh, bw = int(h * rng.uniform(0.2, 0.5)), int(w * rng.uniform(0.15, 0.35))
        top, left = rng.integers(0, h - bh + 1), rng.integers(0, w - bw + 1)
        if rng.random() < 0.5:
            out[top:top + bh, left:left + bw] = rng.integers(0, 256, size=3)
        else:
            out[top:top + bh, left:left + bw] = rng.integers(0, 256, size=(bh, bw, 3))
    return out


def _blur(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    length = max(3, int(round(rgb.shape[1] * rng.uniform(0.05, 0.09))) | 1)
    kernel = np.zeros((length, length), np.float32)
    kernel[length // 2, :] = 1.0 / length
    turn = cv2.getRotationMatrix2D(((length - 1) / 2, (length - 1) / 2), rng.uniform(0, 180), 1.0)
    kernel = cv2.warpAffine(kernel, turn, (length, length))
    return cv2.filter2D(rgb, -1, kernel / kernel.sum(), borderType=cv2.BORDER_REFLECT)


SHIFTS: Dict[str, Callable[[np.ndarray, np.random.Generator], np.ndarray]] = {
    "lighting": _lighting, "occluders": _occluders, "blur": _blur}


class ShiftedDataset(PoseDataset):
    """``base``'s frames under the named shift, each frame changed the same way on every load."""

    def __init__(self, base: PoseDataset, shift: str, seed: int = 0):
        if shift not in SHIFTS:
            raise ValueError(f"unknown shift '{shift}' (choose from {', '.join(SHIFTS)})")
        self.base, self.shift, self.seed = base, shift, seed
        self.positions, self.quaternions = base.positions, base.quaternions
        self.stamps_ns, self.sequence_ids, self.sequential = base.stamps_ns, base.sequence_ids, base.sequential

    def _shifted(self, rgb: np.ndarray, index: int) -> np.ndarray:
        return SHIFTS[self.shift](rgb, np.random.default_rng([self.seed, int(index)]))

    def load_image(self, index: int) -> np.ndarray:
        return self._shifted(self.base.load_image(index), index)

    def iter_images(self) -> Iterator[np.ndarray]:
        """One pass over ``base`` (a bag streams), each frame shifted as :meth:`load_image` shifts it."""
        for index, rgb in enumerate(self.base.iter_images()):
            yield self._shifted(rgb, index)

    def summary(self) -> Dict:
        return {**self.base.summary(), "shift": self.shift}
