"""Orientation errors as rotation vectors, in the map frame or in the camera's own frame.

The map-frame vector is what a ROS pose covariance describes (bench/uncertainty.py); the camera-frame one
splits an error into roll about the optical axis (z) and tilt (x, y), which bench/short_run.py reports
per head, since the equivariant head must read the roll from the image.
"""
from __future__ import annotations

import numpy as np

from eposenet_core import geometry


def rotation_vectors(quaternions: np.ndarray) -> np.ndarray:
    """[B, 3] rotation vectors [rad] (axis times angle, angle in [0, pi]) of (w, x, y, z) quaternions [B, 4]."""
    q = geometry.canonical_quaternion(quaternions)
    sine = np.linalg.norm(q[:, 1:], axis=1, keepdims=True)
    angle = 2.0 * np.arctan2(sine, q[:, :1])
    return np.where(sine > 0, q[:, 1:] * angle / np.maximum(sine, 1e-300), 0.0)


def map_frame_errors(quaternions: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Rotation vectors of the error rotations E with R = E R_true (camera-to-map rotations)."""
    return rotation_vectors(geometry.quaternion_multiply(quaternions, geometry.quaternion_conjugate(truth)))


def camera_frame_errors(quaternions: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Rotation vectors of the error rotations E with R = R_true E: about the camera's own axes (z: the
    optical axis, so the z component is the roll error)."""
    return rotation_vectors(geometry.quaternion_multiply(geometry.quaternion_conjugate(truth), quaternions))
