"""Orientation errors as rotation vectors, in the map frame or in the camera's own frame.

The map-frame vector is what a ROS pose covariance describes (bench/uncertainty.py); the camera-frame one
splits an error into roll about the optical axis (z) and tilt (x, y), which bench/short_run.py reports
per head, since the equivariant head must read the roll from the image.
"""
from __future__ import annotations

import numpy as np

from eposenet_core import geometry


def map_frame_errors(quaternions: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Rotation vectors of the error rotations E with R = E R_true (camera-to-map rotations)."""
    return geometry.rotation_vector(geometry.quaternion_multiply(quaternions, geometry.quaternion_conjugate(truth)))


def camera_frame_errors(quaternions: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Rotation vectors of the error rotations E with R = R_true E: about the camera's own axes (z: the
    optical axis, so the z component is the roll error)."""
    return geometry.rotation_vector(geometry.quaternion_multiply(geometry.quaternion_conjugate(truth), quaternions))
