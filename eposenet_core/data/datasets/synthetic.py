"""The built-in synthetic scene as a dataset: frames render on first use and are kept."""
from __future__ import annotations

from typing import Dict

import numpy as np

from ... import geometry
from ..synthetic_scene import SyntheticSpec, scene_of, split_loop_ids, split_poses
from .base import PoseDataset


class SyntheticDataset(PoseDataset):
    """A split ('train' or 'test') of the synthetic room described by ``spec``."""

    def __init__(self, spec: SyntheticSpec = SyntheticSpec(), split: str = "train"):
        self.spec = spec
        self.split = split
        self.scene = scene_of(spec.seed)
        self.positions, self.quaternions = split_poses(spec, split)
        self.sequence_ids = split_loop_ids(spec, split)
        self._cache: Dict[int, np.ndarray] = {}

    def load_image(self, index: int) -> np.ndarray:
        if index not in self._cache:
            rotation = geometry.quaternion_to_matrix(self.quaternions[index])
            self._cache[index] = self.scene.render(self.spec.intrinsics, self.positions[index], rotation)
        return self._cache[index]

    def summary(self) -> Dict:
        return {"format": "synthetic", "split": self.split, "frames": len(self), "seed": self.spec.seed,
                "size": [self.spec.width, self.spec.height], "roll_deg": self.spec.train_roll_deg
                if self.split == "train" else self.spec.test_roll_deg}
