"""When to seed a localization stack (AMCL's /initialpose) from the node's poses (no ROS imports).

A kidnapped or freshly started robot needs one good global pose; the seed is
the first frame whose calibrated standard deviations are both below their
thresholds, sent once.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from .confidence_gate import ConfidenceGate


class InitialPoseSeed:
    """Accepts exactly one frame: the first with position sigma [m] and orientation sigma [rad] below both limits."""

    def __init__(self, max_position_sigma: float, max_orientation_sigma: float):
        self.limits = ConfidenceGate(max_position_sigma, max_orientation_sigma)
        self.sent = False

    def take(self, sigma: Optional[np.ndarray]) -> bool:
        """True for the frame to send (then never again); ``sigma`` is (position, orientation) or None."""
        if self.sent or sigma is None:
            return False
        if self.limits.passes(sigma):
            self.sent = True
        return self.sent
