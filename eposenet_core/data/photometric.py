"""Photometric augmentation of training crops: random brightness, contrast, saturation and hue, and random light.

A robot meets other exposure and lighting than its training bag held
(bench/uncertainty.py's lighting shift); jittering the colours of each
training crop teaches the regressor to ignore them. The paper trains without
it; MS-Transformer uses it. ``strength`` s draws the brightness, contrast and
saturation factors uniformly from [1 - s, 1 + s] and the hue rotation from
+/- s/2 x 180 deg (docs/training.md, "Augmentation"). The pose label does not
change.

Colours change the whole crop alike; a light moved or dimmed changes the
shading across it. :func:`jitter_light` multiplies the crop's linear radiance
by a smooth random gain field and tints it warmer or cooler, then restores its
mean level as a camera's auto-exposure would (docs/training.md#light-jitter).
"""
from __future__ import annotations

import math

import numpy as np
import torch

# RGB to YIQ and back: hue is a rotation of the (I, Q) chroma plane, luma Y stays.
_TO_YIQ = np.array([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]], dtype=np.float32)
_FROM_YIQ = np.linalg.inv(_TO_YIQ).astype(np.float32)
_LUMA = _TO_YIQ[0]


LIGHT_GRID = 3       # the gain field's control points per side, bilinearly interpolated across the crop
DISPLAY_GAMMA = 2.2  # 8-bit frames to linear radiance and back
# the trainer's --light-jitter: on the camera-like room it held the regression's orientation under other
# light (bench/RESULTS.md, "`--light-jitter 0.5` against the default"; docs/training.md#light-jitter)
DEFAULT_LIGHT_JITTER = 0.5
EXPOSURE_ROUNDS = 4  # auto-exposure's passes: each rescales the clipped frame towards the old mean level


def _uniform_draws(generator: torch.Generator) -> np.ndarray:
    """Four draws in [-1, 1): brightness, contrast, saturation, hue."""
    return torch.rand(4, generator=generator).numpy() * 2.0 - 1.0


def jitter_colours(image: np.ndarray, strength: float, generator: torch.Generator) -> np.ndarray:
    """``image`` (H, W, 3 RGB uint8) with brightness, contrast, saturation and hue changed by random
    amounts within ``strength`` (drawn from ``generator``, so a seeded sample is jittered alike every time)."""
    if not 0.0 < strength <= 1.0:
        raise ValueError(f"colour jitter strength must be in (0, 1], got {strength}")
    draws = _uniform_draws(generator)
    brightness, contrast, saturation = 1.0 + strength * draws[:3]
    hue = float(draws[3]) * strength * math.pi / 2.0
    rgb = image.astype(np.float32) * brightness
    grey = rgb @ _LUMA
    rgb = (rgb - grey.mean()) * contrast + grey.mean()
    grey = rgb @ _LUMA
    rgb = (rgb - grey[..., None]) * saturation + grey[..., None]
    cos, sin = math.cos(hue), math.sin(hue)
    rotation = np.array([[1.0, 0.0, 0.0], [0.0, cos, -sin], [0.0, sin, cos]], dtype=np.float32)
    rgb = rgb @ (_FROM_YIQ @ rotation @ _TO_YIQ).T
    return np.clip(np.rint(rgb), 0, 255).astype(np.uint8)


def jitter_light(image: np.ndarray, strength: float, generator: torch.Generator) -> np.ndarray:
    """``image`` (H, W, 3 RGB uint8) as under another light: its linear radiance times a gain field smooth
    across the crop (log-gains drawn within +/- ``strength`` at LIGHT_GRID x LIGHT_GRID points) and a tint
    (red times exp(t), blue times exp(-t), t within +/- ``strength``/2), exposed back to its mean linear luma
    (within what clipping at full scale leaves reachable)."""
    if not 0.0 < strength <= 1.0:
        raise ValueError(f"light jitter strength must be in (0, 1], got {strength}")
    draws = torch.rand(LIGHT_GRID * LIGHT_GRID + 1, generator=generator) * 2.0 - 1.0
    grid = (strength * draws[:-1]).reshape(1, 1, LIGHT_GRID, LIGHT_GRID)
    field = torch.nn.functional.interpolate(grid, size=image.shape[:2], mode="bilinear", align_corners=True)
    tint = float(draws[-1]) * strength / 2.0
    gains = np.exp(field[0, 0].numpy())[..., None] * np.exp([tint, 0.0, -tint]).astype(np.float32)
    linear = (image.astype(np.float32) / 255.0) ** DISPLAY_GAMMA
    level = float((linear @ _LUMA).mean())
    for _ in range(EXPOSURE_ROUNDS):
        lit = np.clip(linear * gains, 0.0, 1.0)
        gains *= level / max(float((lit @ _LUMA).mean()), 1e-6)
    lit = np.clip(linear * gains, 0.0, 1.0)
    return np.clip(np.rint(255.0 * lit ** (1.0 / DISPLAY_GAMMA)), 0, 255).astype(np.uint8)
