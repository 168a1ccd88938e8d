"""Image preprocessing: shorter side resized to 256, a 225 crop (random and optionally rolled in
training, see :mod:`eposenet_core.data.training_frames`; centred for inference); both sizes are
configurable and stored with the model. numpy and OpenCV only: the ONNX node path imports no torch.

The paper crops 224 px; we default to 225 because a C_N network is exactly
equivariant to 90-degree rotations only on square inputs whose side is
1 mod 32 (every stride-2 stage then keeps an odd size and a centre pixel).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Tuple

import cv2
import numpy as np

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

    def centre_offsets(self, shape: Tuple[int, int]) -> Tuple[int, int]:
        """Top-left corner of the centred crop of an image of ``shape`` (height, width)."""
        h, w = shape
        return (h - self.crop_size) // 2, (w - self.crop_size) // 2

    def crop_at(self, resized: np.ndarray, top: int, left: int) -> np.ndarray:
        return resized[top:top + self.crop_size, left:left + self.crop_size]

    def for_inference(self, rgb: np.ndarray) -> np.ndarray:
        """Batch [1, 3, crop, crop] float32 in [0, 1] of one RGB uint8 image: resize, centre crop."""
        resized = self.resize(rgb)
        crop = self.crop_at(resized, *self.centre_offsets(resized.shape[:2]))
        return chw_float(crop)[None]

    @staticmethod
    def square_offsets(shape: Tuple[int, int]) -> Tuple[int, int, int]:
        """(top, left, side) of the largest centred square of a resized image of ``shape`` (height, width):
        the view retrieval keys of format 5 are taken from (docs/retrieval.md, "Keys")."""
        h, w = shape
        side = min(h, w)
        return (h - side) // 2, (w - side) // 2, side

    def key_view(self, resized: np.ndarray) -> np.ndarray:
        """The centred square of a resized RGB image as float32 [3, side, side] in [0, 1]."""
        top, left, side = self.square_offsets(resized.shape[:2])
        return chw_float(resized[top:top + side, left:left + side])

    def for_inference_with_view(self, rgb: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """(network batch [1, 3, crop, crop], key view [1, 3, side, side]) of one RGB uint8 image, resized once."""
        resized = self.resize(rgb)
        crop = self.crop_at(resized, *self.centre_offsets(resized.shape[:2]))
        return chw_float(crop)[None], self.key_view(resized)[None]

    def to_dict(self) -> Dict[str, int]:
        return {"image_size": self.image_size, "crop_size": self.crop_size}


def chw_float(rgb: np.ndarray) -> np.ndarray:
    """float32 array [3, H, W] in [0, 1] of an RGB uint8 image (H, W, 3)."""
    return np.ascontiguousarray(rgb.transpose(2, 0, 1), dtype=np.float32) / np.float32(255.0)


def is_exact_size(side: int) -> bool:
    """Whether a square input of ``side`` pixels keeps 90-degree rotations exact through ResNet18's strides."""
    return side % EQUIVARIANT_MODULUS == 1


def nearest_exact_sizes(side: int) -> Tuple[int, int]:
    """The exact sizes (1 mod 32) just below and just above ``side`` (the lower one at least 1)."""
    below = max(1, (side - 1) // EQUIVARIANT_MODULUS * EQUIVARIANT_MODULUS + 1)
    return below, below + EQUIVARIANT_MODULUS
