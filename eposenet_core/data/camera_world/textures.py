"""Surface images: crops of the real photographs scikit-image ships, and procedural plaster, concrete
and wood whose noise falls off like a photograph's (power spectrum slope near -3)."""
from __future__ import annotations

from functools import lru_cache
from typing import Tuple

import cv2
import numpy as np

# scikit-image's photographs that load without a download; grey ones are repeated to RGB.
PHOTOGRAPHS = ("astronaut", "brick", "camera", "chelsea", "coffee", "coins", "grass", "gravel", "hubble_deep_field",
               "moon", "stereo_motorcycle", "page", "rocket", "text", "retina", "immunohistochemistry")


@lru_cache(maxsize=None)
def photograph(name: str) -> np.ndarray:
    """One of scikit-image's bundled photographs as RGB uint8 (read-only, cached)."""
    if name not in PHOTOGRAPHS:
        raise ValueError(f"unknown photograph '{name}' (choose from {', '.join(PHOTOGRAPHS)})")
    from skimage import data

    image = getattr(data, name)()
    image = np.asarray(image[0] if isinstance(image, tuple) else image)  # stereo_motorcycle: the left view
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=2)
    image = np.ascontiguousarray(image[..., :3]).astype(np.uint8)
    image.setflags(write=False)
    return image


def photo_crop(rng: np.random.Generator, name: str, size: Tuple[int, int], min_share: float = 0.4) -> np.ndarray:
    """A random crop of photograph ``name`` covering at least ``min_share`` of its shorter side, resized to
    ``size`` (width, height) with area averaging."""
    image = photograph(name)
    h, w = image.shape[:2]
    aspect = size[0] / size[1]
    side = rng.uniform(min_share, 1.0) * min(h, w * 1.0 / aspect)
    ch, cw = int(side), int(min(w, side * aspect))
    y0, x0 = int(rng.integers(0, h - ch + 1)), int(rng.integers(0, w - cw + 1))
    crop = image[y0:y0 + ch, x0:x0 + cw]
    return cv2.resize(crop, size, interpolation=cv2.INTER_AREA)


def fractal_noise(rng: np.random.Generator, size: int, slope: float = -3.0) -> np.ndarray:
    """Zero-mean, unit-variance noise (size x size) whose radially averaged power spectrum falls as
    f^slope, periodic so that it tiles without seams."""
    fy = np.fft.fftfreq(size)[:, None]
    fx = np.fft.fftfreq(size)[None, :]
    radius = np.hypot(fx, fy)
    radius[0, 0] = 1.0
    amplitude = radius ** (slope / 2.0)
    amplitude[0, 0] = 0.0
    phase = rng.uniform(0, 2 * np.pi, size=(size, size))
    field = np.real(np.fft.ifft2(amplitude * np.exp(1j * phase)))
    return (field - field.mean()) / (field.std() + 1e-12)


def _tint(grey: np.ndarray, colour: np.ndarray) -> np.ndarray:
    return np.clip(grey[..., None] * colour[None, None, :], 0, 255).astype(np.uint8)


def plaster(rng: np.random.Generator, size: int = 256, colour=None) -> np.ndarray:
    """A nearly blank painted wall: a pale colour with faint low-contrast mottling."""
    colour = np.asarray(colour if colour is not None else rng.uniform([200, 195, 185], [235, 232, 225]))
    grey = 1.0 + 0.025 * fractal_noise(rng, size, slope=-3.2)
    return _tint(grey, colour)


def concrete(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Grey concrete: fractal noise with pores."""
    grey = 1.0 + 0.12 * fractal_noise(rng, size, slope=-2.8)
    pores = rng.random((size, size)) < 0.004
    grey[cv2.dilate(pores.astype(np.uint8), np.ones((2, 2), np.uint8)) > 0] *= 0.6
    return _tint(grey, np.array([150.0, 148.0, 144.0]) * rng.uniform(0.8, 1.1))


def wood(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Wood planks: grain streaks along x, bent by noise, in a brown of the seed's choosing."""
    yy, xx = np.mgrid[0:size, 0:size] / size
    warp = 0.04 * fractal_noise(rng, size, slope=-3.5)
    grain = np.sin(2 * np.pi * (int(rng.integers(18, 30)) * (yy + warp)))  # whole cycles: the tile repeats
    count = int(rng.integers(3, 6))
    planks = np.floor(yy * count).astype(int)
    grey = rng.uniform(0.85, 1.1, size=count)[planks] * (1.0 + 0.10 * grain
                                                         + 0.05 * fractal_noise(rng, size, slope=-3.0))
    seam = ((yy * count) % 1.0 < 0.015) | (xx > 0.995)
    grey[seam] *= 0.55
    base = rng.uniform([120, 75, 40], [175, 120, 75])
    return _tint(grey, base)


def door_panel(rng: np.random.Generator, size: Tuple[int, int] = (128, 256)) -> np.ndarray:
    """A painted door (width, height): two recessed panels and a handle, the same for every door of a seed."""
    w, h = size
    image = plaster(rng, max(w, h), colour=rng.uniform([150, 120, 90], [200, 180, 150]))[:h, :w].copy()
    for top, bottom in ((0.08, 0.45), (0.55, 0.92)):
        cv2.rectangle(image, (int(0.15 * w), int(top * h)), (int(0.85 * w), int(bottom * h)),
                      tuple(int(c * 0.8) for c in image[0, 0]), thickness=3)
    cv2.circle(image, (int(0.85 * w), int(0.5 * h)), max(2, w // 24), (60, 60, 60), thickness=-1)
    return image
