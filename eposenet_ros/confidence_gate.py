"""Which frames the localizer is too unsure of to publish as its pose (no ROS imports).

A model trained with ``--uncertainty`` gives every frame calibrated standard
deviations; a frame whose position or orientation sigma exceeds its limit is
one the node treats as lost: it still goes out on ``pose_with_covariance``
(whose covariance says how unsure it is) but not on ``pose``, it is counted
in /diagnostics, and it never seeds ``initialpose_topic`` (docs/node.md,
"Confidence gate").

The sigmas the limits test are those of the pose the node publishes: with a
mounting, the base pose, whose position also moves with the camera's
orientation through the lever arm; and over the dimensions its consumer
fuses: the whole pose, or (``planar``) x, y and yaw, what AMCL and a
``two_d_mode`` filter take.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

GATE_DIMENSIONS = ("pose", "planar")


def fused_sigma(covariance: np.ndarray, dimensions: str = "pose") -> np.ndarray:
    """(position, orientation) sigma of a published 6x6 covariance (x, y, z, rotation about x, y, z) over
    ``dimensions``: the largest standard deviation of any position direction and of any rotation (``pose``),
    or of any direction in the x-y plane and of the yaw (``planar``)."""
    covariance = np.asarray(covariance, dtype=np.float64).reshape(6, 6)
    if dimensions == "planar":
        return np.sqrt([np.linalg.eigvalsh(covariance[:2, :2])[-1], covariance[5, 5]])
    return np.sqrt([np.linalg.eigvalsh(covariance[:3, :3])[-1], np.linalg.eigvalsh(covariance[3:, 3:])[-1]])


class ConfidenceGate:
    """Position sigma [m] and orientation sigma [rad] limits; a limit of 0 is off."""

    def __init__(self, max_position_sigma: float = 0.0, max_orientation_sigma: float = 0.0):
        self.max_position_sigma = float(max_position_sigma)
        self.max_orientation_sigma = float(max_orientation_sigma)

    @property
    def enabled(self) -> bool:
        return self.max_position_sigma > 0 or self.max_orientation_sigma > 0

    def passes(self, sigma: Optional[np.ndarray]) -> bool:
        """Whether a frame with ``sigma`` (position, orientation, as :func:`fused_sigma` gives them; None
        without uncertainty) is confident enough."""
        if sigma is None or not self.enabled:
            return True
        position_ok = not self.max_position_sigma or sigma[0] <= self.max_position_sigma
        orientation_ok = not self.max_orientation_sigma or sigma[1] <= self.max_orientation_sigma
        return bool(position_ok and orientation_ok)
