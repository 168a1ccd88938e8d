"""Training and evaluation samples: cached resized frames, random (optionally rolled) or centred
crops, as torch tensors."""
from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence, Tuple, Union

import numpy as np
import torch

from .datasets.base import PoseDataset
from .frame_cache import FrameCache
from ..runtime.preprocessing import Preprocessing, chw_float
from .photometric import jitter_colours, jitter_light
from .roll_augmentation import rolled_crop, rolled_quaternion


def random_offsets(preprocessing: Preprocessing, shape: Tuple[int, int],
                   generator: torch.Generator) -> Tuple[int, int]:
    """Top-left corner of a random crop of an image of ``shape`` (height, width)."""
    h, w = shape
    top = int(torch.randint(0, h - preprocessing.crop_size + 1, (1,), generator=generator))
    left = int(torch.randint(0, w - preprocessing.crop_size + 1, (1,), generator=generator))
    return top, left


class TrainingFrames(torch.utils.data.Dataset):
    """Tensors (image, position, quaternion) of a PoseDataset, from a disk cache of the resized frames.

    Each frame is decoded and resized once, in one pass, into a
    :class:`~eposenet_core.data.frame_cache.FrameCache` (in ``cache_dir``, or a
    temporary folder), so memory does not grow with the data. With
    ``random_crop`` each sample's crop comes from a generator seeded by (crop
    seed, sample index); the crop seed is ``crop_seed`` or, when the sample is
    asked for as ``(crop_seed, index)`` as the trainer's DataLoader does, the
    one given. A resumed epoch, any sharding over processes and any number of
    loader workers therefore crop every image alike. ``roll_deg`` > 0 (random
    crops only) also rolls each crop by an angle drawn from the same generator
    within +/- ``roll_deg`` and rolls its label to match; ``light_jitter`` > 0
    and ``colour_jitter`` > 0 (random crops only) then relight it and jitter its
    colours with those strengths (:mod:`~eposenet_core.data.photometric`).
    """

    def __init__(self, base: PoseDataset, preprocessing: Preprocessing, random_crop: bool, roll_deg: float = 0.0,
                 cache_dir: Optional[Path] = None, name: str = "frames", colour_jitter: float = 0.0,
                 light_jitter: float = 0.0):
        if (roll_deg or colour_jitter or light_jitter) and not random_crop:
            raise ValueError("roll, light and colour augmentation apply to random training crops only")
        self.base = base
        self.preprocessing = preprocessing
        self.random_crop = random_crop
        self.roll_deg = float(roll_deg)
        self.colour_jitter = float(colour_jitter)
        self.light_jitter = float(light_jitter)
        self.crop_seed = 0
        self.frames = FrameCache(base, preprocessing.resize, cache_dir, name)
        self._positions = torch.as_tensor(base.positions, dtype=torch.float32)
        self._quaternions = torch.as_tensor(base.quaternions, dtype=torch.float32)

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, key: Union[int, Tuple[int, int]]):
        crop_seed, index = key if isinstance(key, tuple) else (self.crop_seed, key)
        resized = self.frames[index]
        quaternion = self._quaternions[index]
        if not self.random_crop:
            crop = self.preprocessing.crop_at(resized, *self.preprocessing.centre_offsets(resized.shape[:2]))
        else:
            generator = torch.Generator().manual_seed(crop_seed * 1_000_003 + index)
            top, left = random_offsets(self.preprocessing, resized.shape[:2], generator)
            if not self.roll_deg:
                crop = self.preprocessing.crop_at(resized, top, left)
            else:
                angle = float(torch.empty(1).uniform_(-self.roll_deg, self.roll_deg, generator=generator))
                crop = rolled_crop(resized, top, left, self.preprocessing.crop_size, angle)
                quaternion = torch.as_tensor(rolled_quaternion(self.base.quaternions[index], angle),
                                             dtype=torch.float32)
            if self.light_jitter:
                crop = jitter_light(crop, self.light_jitter, generator)
            if self.colour_jitter:
                crop = jitter_colours(crop, self.colour_jitter, generator)
        return torch.from_numpy(chw_float(crop)), self._positions[index], quaternion

    def key_view(self, index: int) -> np.ndarray:
        """Frame ``index``'s key view [3, V, V]: the resized frame's centred square (retrieval keys)."""
        return self.preprocessing.key_view(self.frames[index])


class RolledFrames(TrainingFrames):
    """Centred crops each rolled by its own fixed angle (``angles_deg``, one per frame), labels rolled to
    match: held-out frames as a camera rolled away from the training frames sees them, for fitting the
    retrieval fusion of rolled queries (evaluation/training_descriptors.py)."""

    def __init__(self, base: PoseDataset, preprocessing: Preprocessing, angles_deg: Sequence[float],
                 cache_dir: Optional[Path] = None):
        super().__init__(base, preprocessing, random_crop=False, cache_dir=cache_dir, name="rolled")
        if len(angles_deg) != len(base):
            raise ValueError(f"{len(angles_deg)} roll angles for {len(base)} frames")
        self.angles_deg = np.asarray(angles_deg, np.float64)
        self._rolled = np.array([rolled_quaternion(q, a) for q, a in zip(base.quaternions, self.angles_deg)],
                                np.float64).reshape(-1, 4)

    def __getitem__(self, key: Union[int, Tuple[int, int]]):
        index = key[1] if isinstance(key, tuple) else key
        resized = self.frames[index]
        top, left = self.preprocessing.centre_offsets(resized.shape[:2])
        angle = float(self.angles_deg[index])
        crop = rolled_crop(resized, top, left, self.preprocessing.crop_size, angle)
        return (torch.from_numpy(chw_float(crop)), self._positions[index],
                torch.as_tensor(self._rolled[index], dtype=torch.float32))

    def key_view(self, index: int) -> np.ndarray:
        """The centred square rolled by the frame's angle, as the crop is."""
        resized = self.frames[index]
        top, left, side = self.preprocessing.square_offsets(resized.shape[:2])
        return chw_float(rolled_crop(resized, top, left, side, float(self.angles_deg[index])))

    def quaternions(self) -> np.ndarray:
        """Every frame's rolled label [N, 4] (w, x, y, z)."""
        return self._rolled
