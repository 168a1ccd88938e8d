"""When to seed a localization stack (AMCL's /initialpose) from the node's poses (no ROS imports).

A kidnapped or freshly started robot needs one good global pose; the seed is
the first frame that passes the confidence gate and whose calibrated
standard deviations over what AMCL takes (x-y and yaw of the published pose,
``confidence_gate.fused_sigma``) are both below their thresholds, sent once.
A relocalize request arms it again: the next such frame is sent, and the
request learns that it was (docs/node.md, "Relocalize on demand").
"""
from __future__ import annotations

import threading
from typing import Optional

import numpy as np

from .confidence_gate import ConfidenceGate


class SeedRequest:
    """One arming of the seed: :meth:`wait` returns the sent frame's sigma, or None when cancelled or timed out."""

    def __init__(self) -> None:
        self.done = threading.Event()
        self.sigma: Optional[np.ndarray] = None

    def wait(self, timeout_s: float) -> Optional[np.ndarray]:
        self.done.wait(timeout_s)
        return self.sigma


class InitialPoseSeed:
    """Accepts exactly one frame per arming: the first ungated one with x-y sigma [m] and yaw sigma [rad]
    below both limits. It is armed from the start; :meth:`arm` arms it again."""

    def __init__(self, max_position_sigma: float, max_orientation_sigma: float):
        self.limits = ConfidenceGate(max_position_sigma, max_orientation_sigma)
        self._lock = threading.Lock()
        self.sent = False
        self.requested = False  # a relocalize request is waiting (not the start-up arming)
        self.request = SeedRequest()
        self.seen = 0  # frames with a sigma since the last arming
        self.best: Optional[np.ndarray] = None  # the sigma of the most confident of them (by position)

    def take(self, sigma: Optional[np.ndarray], gated: bool = False) -> bool:
        """True for the frame to send (then never again until armed); ``sigma`` is (x-y, yaw) or None; a
        frame the confidence gate held back (``gated``) is counted but never sent."""
        if sigma is None:
            return False
        with self._lock:
            if self.sent:
                return False
            self.seen += 1
            if self.best is None or sigma[0] < self.best[0]:
                self.best = np.asarray(sigma, dtype=np.float64).copy()
            if gated or not self.limits.passes(sigma):
                return False
            self.sent, self.requested = True, False
            self.request.sigma = np.asarray(sigma, dtype=np.float64).copy()
            self.request.done.set()
            return True

    def arm(self) -> SeedRequest:
        """Send the next frame within the limits (cancelling a request still waiting); its request says when."""
        with self._lock:
            self.request.done.set()
            self.sent, self.requested, self.seen, self.best = False, True, 0, None
            self.request = SeedRequest()
            return self.request

    def cancel(self, request: Optional[SeedRequest] = None) -> Optional[np.ndarray]:
        """End a relocalize request: ``request`` (one that timed out) while it is the current one, or
        (None) whichever is waiting, as a node that stops answering frames does; the start-up arming is
        left alone. Returns the request's sent sigma when a frame was taken for it after all."""
        with self._lock:
            current = self.request if request is None else request
            if current.sigma is not None or current is not self.request or not self.requested:
                return current.sigma
            self.sent, self.requested = True, False
            current.done.set()
            return None

    def why_not(self) -> str:
        """Why no frame was sent since the last arming, for a request that timed out."""
        with self._lock:
            if not self.seen:
                return "no frame with a calibrated sigma arrived"
            limits = self.limits
            return (f"{self.seen} frame(s) arrived, none ungated and within {limits.max_position_sigma:g} m and "
                    f"{limits.max_orientation_sigma:g} rad; the most confident had x-y sigma "
                    f"{self.best[0]:.3f} m and yaw sigma {self.best[1]:.3f} rad")
