"""Image preprocessing: shorter side resized to 256, a random 225 crop for training (optionally
rolled), the centre crop for evaluation; both sizes are configurable and stored with the model.

The paper crops 224 px; we default to 225 because a C_N network is exactly
equivariant to 90-degree rotations only on square inputs whose side is
1 mod 32 (every stride-2 stage then keeps an odd size and a centre pixel).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Optional, Tuple, Union

import cv2
import numpy as np
import torch

from .datasets.base import PoseDataset
from .frame_cache import FrameCache
from .roll_augmentation import rolled_crop, rolled_quaternion

EQUIVARIANT_MODULUS = 32
# A resized frame may hold at most this many times image_size^2 pixels (a 32:1 panorama).
MAX_RESIZED_AREA = 32


class OversizedFrame(ValueError):
    """A frame whose resized form would be too large (an extreme aspect ratio): refused before any allocation."""


@dataclass(frozen=True)
class Preprocessing:
    """Resize the shorter side to ``image_size`` then crop a ``crop_size`` square."""

    image_size: int = 256
    crop_size: int = 225

    def __post_init__(self) -> None:
        if self.crop_size > self.image_size:
            raise ValueError(f"crop size {self.crop_size} exceeds image size {self.image_size}")
        if self.crop_size < 1:
            raise ValueError("crop size must be positive")

    def resized_size(self, height: int, width: int) -> Tuple[int, int]:
        """(width, height) after resizing; OversizedFrame when that exceeds MAX_RESIZED_AREA * image_size^2."""
        if height < 1 or width < 1:
            raise OversizedFrame(f"frame of {width}x{height} pixels has no area")
        scale = self.image_size / min(height, width)
        size = (max(self.crop_size, int(round(width * scale))), max(self.crop_size, int(round(height * scale))))
        if size[0] * size[1] > MAX_RESIZED_AREA * self.image_size ** 2:
            raise OversizedFrame(f"frame of {width}x{height} pixels would resize to {size[0]}x{size[1]}; aspect "
                                 f"ratios beyond {MAX_RESIZED_AREA}:1 are refused")
        return size

    def resize(self, rgb: np.ndarray) -> np.ndarray:
        """Resize so the shorter side is ``image_size`` pixels (area filter when shrinking)."""
        h, w = rgb.shape[:2]
        size = self.resized_size(h, w)
        scale = self.image_size / min(h, w)
        if size == (w, h):
            return rgb
        interpolation = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
        return cv2.resize(rgb, size, interpolation=interpolation)

    def crop_offsets(self, shape: Tuple[int, int], generator: Optional[torch.Generator]) -> Tuple[int, int]:
        """Top-left corner of the crop: random with ``generator``, centred without."""
        h, w = shape
        if generator is None:
            return (h - self.crop_size) // 2, (w - self.crop_size) // 2
        top = int(torch.randint(0, h - self.crop_size + 1, (1,), generator=generator))
        left = int(torch.randint(0, w - self.crop_size + 1, (1,), generator=generator))
        return top, left

    def crop(self, resized: np.ndarray, generator: Optional[torch.Generator] = None) -> np.ndarray:
        top, left = self.crop_offsets(resized.shape[:2], generator)
        return resized[top:top + self.crop_size, left:left + self.crop_size]

    def to_tensor(self, rgb: np.ndarray, generator: Optional[torch.Generator] = None) -> torch.Tensor:
        """Float tensor [3, crop, crop] in [0, 1] of an already resized image."""
        return image_tensor(self.crop(rgb, generator))

    def for_inference(self, rgb: np.ndarray) -> torch.Tensor:
        """Batch [1, 3, crop, crop] of one RGB uint8 image: resize, centre crop, scale to [0, 1]."""
        return self.to_tensor(self.resize(rgb)).unsqueeze(0)

    def to_dict(self) -> Dict[str, int]:
        return {"image_size": self.image_size, "crop_size": self.crop_size}


def image_tensor(rgb: np.ndarray) -> torch.Tensor:
    """Float tensor [3, H, W] in [0, 1] of an RGB uint8 image (H, W, 3)."""
    return torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float() / 255.0


def is_exact_size(side: int) -> bool:
    """Whether a square input of ``side`` pixels keeps 90-degree rotations exact through ResNet18's strides."""
    return side % EQUIVARIANT_MODULUS == 1


def nearest_exact_sizes(side: int) -> Tuple[int, int]:
    """The exact sizes (1 mod 32) just below and just above ``side`` (the lower one at least 1)."""
    below = max(1, (side - 1) // EQUIVARIANT_MODULUS * EQUIVARIANT_MODULUS + 1)
    return below, below + EQUIVARIANT_MODULUS


class TrainingFrames(torch.utils.data.Dataset):
    """Tensors (image, position, quaternion) of a PoseDataset, from a disk cache of the resized frames.

    Each frame is decoded and resized once, in one pass, into a
    :class:`~eposenet_core.frame_cache.FrameCache` (in ``cache_dir``, or a
    temporary folder), so memory does not grow with the data. With
    ``random_crop`` each sample's crop comes from a generator seeded by (crop
    seed, sample index); the crop seed is ``crop_seed`` or, when the sample is
    asked for as ``(crop_seed, index)`` as the trainer's DataLoader does, the
    one given. A resumed epoch, any sharding over processes and any number of
    loader workers therefore crop every image alike. ``roll_deg`` > 0 (random
    crops only) also rolls each crop by an angle drawn from the same generator
    within +/- ``roll_deg`` and rolls its label to match.
    """

    def __init__(self, base: PoseDataset, preprocessing: Preprocessing, random_crop: bool, roll_deg: float = 0.0,
                 cache_dir: Optional[Path] = None, name: str = "frames"):
        if roll_deg and not random_crop:
            raise ValueError("roll augmentation applies to random training crops only")
        self.base = base
        self.preprocessing = preprocessing
        self.random_crop = random_crop
        self.roll_deg = float(roll_deg)
        self.crop_seed = 0
        self.frames = FrameCache(base, preprocessing.resize, cache_dir, name)
        self._positions = torch.as_tensor(base.positions, dtype=torch.float32)
        self._quaternions = torch.as_tensor(base.quaternions, dtype=torch.float32)

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, key: Union[int, Tuple[int, int]]):
        crop_seed, index = key if isinstance(key, tuple) else (self.crop_seed, key)
        generator = torch.Generator().manual_seed(crop_seed * 1_000_003 + index) if self.random_crop else None
        resized = self.frames[index]
        if not self.roll_deg:
            return self.preprocessing.to_tensor(resized, generator), self._positions[index], self._quaternions[index]
        top, left = self.preprocessing.crop_offsets(resized.shape[:2], generator)
        angle = float(torch.empty(1).uniform_(-self.roll_deg, self.roll_deg, generator=generator))
        image = rolled_crop(resized, top, left, self.preprocessing.crop_size, angle)
        quaternion = rolled_quaternion(self.base.quaternions[index], angle)
        return image_tensor(image), self._positions[index], torch.as_tensor(quaternion, dtype=torch.float32)
