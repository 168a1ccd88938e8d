"""Which frames the localizer is too unsure of to publish as its pose (no ROS imports).

A model trained with ``--uncertainty`` gives every frame calibrated standard
deviations; a frame whose position or orientation sigma exceeds its limit is
one the node treats as lost: it still goes out on ``pose_with_covariance``
(whose covariance says how unsure it is) but not on ``pose``, it is counted
in /diagnostics, and it never seeds ``initialpose_topic`` (docs/node.md,
"Confidence gate").
"""
from __future__ import annotations

from typing import Optional

import numpy as np


class ConfidenceGate:
    """Position sigma [m] and orientation sigma [rad] limits; a limit of 0 is off."""

    def __init__(self, max_position_sigma: float = 0.0, max_orientation_sigma: float = 0.0):
        self.max_position_sigma = float(max_position_sigma)
        self.max_orientation_sigma = float(max_orientation_sigma)

    @property
    def enabled(self) -> bool:
        return self.max_position_sigma > 0 or self.max_orientation_sigma > 0

    def passes(self, sigma: Optional[np.ndarray]) -> bool:
        """Whether a frame with ``sigma`` (position, orientation; None without uncertainty) is confident enough."""
        if sigma is None or not self.enabled:
            return True
        position_ok = not self.max_position_sigma or sigma[0] <= self.max_position_sigma
        orientation_ok = not self.max_orientation_sigma or sigma[1] <= self.max_orientation_sigma
        return bool(position_ok and orientation_ok)
