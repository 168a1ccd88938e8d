"""Photometric augmentation of training crops: random brightness, contrast, saturation and hue.

A robot meets other exposure and lighting than its training bag held
(bench/uncertainty.py's lighting shift); jittering the colours of each
training crop teaches the regressor to ignore them. The paper trains without
it; MS-Transformer uses it. ``strength`` s draws the brightness, contrast and
saturation factors uniformly from [1 - s, 1 + s] and the hue rotation from
+/- s/2 x 180 deg (docs/training.md, "Augmentation"). The pose label does not
change.
"""
from __future__ import annotations

import math

import numpy as np
import torch

# RGB to YIQ and back: hue is a rotation of the (I, Q) chroma plane, luma Y stays.
_TO_YIQ = np.array([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]], dtype=np.float32)
_FROM_YIQ = np.linalg.inv(_TO_YIQ).astype(np.float32)
_LUMA = _TO_YIQ[0]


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
