"""Camera-roll augmentation: rotate a training image about its crop centre and roll its label to match.

Rotating the image counter-clockwise (as displayed, rows downwards) by ``a``
about the principal point is what a camera rolled by ``+a`` about its optical
axis sees (camera-to-world ``R @ Rz(a)``, OpenCV axes); the synthetic renderer
pins that sign in the tests. Pixels the rotation brings in from outside the
image are black.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from .. import geometry

OPTICAL_AXIS = np.array([0.0, 0.0, 1.0])


def rolled_crop(image: np.ndarray, top: int, left: int, size: int, angle_deg: float) -> np.ndarray:
    """The ``size`` square at (``top``, ``left``) of ``image`` rotated counter-clockwise by ``angle_deg``
    about that square's centre; one interpolation, no intermediate full-size image."""
    centre = (left + (size - 1) / 2.0, top + (size - 1) / 2.0)
    matrix = cv2.getRotationMatrix2D(centre, angle_deg, 1.0)
    matrix[:, 2] -= (left, top)
    return cv2.warpAffine(image, matrix, (size, size), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def rolled_quaternion(q: np.ndarray, angle_deg: float) -> np.ndarray:
    """Camera-to-world orientation ``R(q) @ Rz(angle)`` of the camera rolled by ``angle_deg``."""
    return geometry.quaternion_multiply(q, geometry.quaternion_from_axis_angle(OPTICAL_AXIS, math.radians(angle_deg)))
