"""What ``pose_with_covariance`` carries for a model with per-frame uncertainty: the variance-matched
covariance an EKF weighs a fix by (the default), or the 95%-quantile one that a 95% ellipse draws; and the
Mahalanobis thresholds that reject a chosen share of good fixes under the first (docs/node.md, "Covariance");
and the wider covariance the AMCL seed carries (docs/node.md, "Relocalization seed").

The calibrated sigma of every answer is a 95% quantile (runtime/uncertainty.py); the file's covariance fit of
the answer that was published turns it into the variance-matched one. No ROS imports: the node and tests
share it.
"""
from __future__ import annotations

from typing import Dict, List, Optional

import numpy as np

from eposenet_core.runtime.uncertainty import PLANAR, CovarianceFit

# AMCL spreads a seed's particles over about 3 sigma, and a filter whose particles miss the true pose cannot
# recover it: the seed's covariance is widened until 3 sigma holds this share of the calibration frames
SEED_LEVEL, SEED_SIGMAS = 0.99, 3.0


class PublishedCovariance:
    """The covariance kind (``variance`` or ``quantile``), the covariance fit of each answer the node may
    publish (None where its file carries none) and the level its rejection thresholds are stated at."""

    def __init__(self, kind: str, fits: Dict[str, Optional[CovarianceFit]], level: float = 0.95):
        """``kind`` of COVARIANCES and ``level`` of REJECTION_LEVELS, as the node's parameter checks leave them."""
        self.kind, self.fits, self.level = kind, fits, level

    @property
    def unfitted(self) -> List[str]:
        """The answers whose variance-matched covariance is unknown (their files carry no fit): they go out
        with the quantile covariance."""
        return sorted(source for source, fit in self.fits.items() if fit is None) if self.kind == "variance" else []

    def sigma(self, sigma: np.ndarray, source: str) -> np.ndarray:
        """The sigma (position [m], orientation [rad]) whose covariance is published for an answer of
        ``source`` with calibrated ``sigma``."""
        fit = self.fits.get(source)
        return fit.variance_sigma(sigma) if self.kind == "variance" and fit is not None else sigma

    def seed_sigma(self, sigma: np.ndarray, source: str) -> np.ndarray:
        """The sigma whose covariance the seed carries: the variance-matched sigma times the answer's (x, y, yaw)
        distance at :data:`SEED_LEVEL` over :data:`SEED_SIGMAS` (a frame inside that distance has x, y inside
        the seed's 3-sigma circle and yaw within 3 sigma), never below :meth:`sigma`'s (what
        ``pose_with_covariance`` carries), which it is where the fit states no planar distance."""
        published = self.sigma(sigma, source)
        fit = self.fits.get(source)
        distance = None if fit is None else fit.threshold(PLANAR, SEED_LEVEL)
        if distance is None:  # no fit, or one from before the planar thresholds
            return published
        return np.maximum(published, fit.variance_sigma(sigma) * (distance / SEED_SIGMAS))

    def thresholds(self) -> Dict[str, float]:
        """The Mahalanobis distances (robot_localization's ``pose0_rejection_threshold``) that keep
        ``level`` of good fixes over the 6-D pose, over 3-D position and over (x, y, yaw) (``two_d_mode``), the
        largest over the answers that may be published; empty for the quantile covariance or without fits,
        and no planar one where a fit from before it states none."""
        fits = [fit for fit in self.fits.values() if fit is not None]
        if self.kind != "variance" or not fits:
            return {}
        stated = {name: [f.threshold(dimensions, self.level) for f in fits]
                  for name, dimensions in (("pose0", "pose"), ("position", "position"), ("planar", PLANAR))}
        return {f"{name}_rejection_threshold_{100 * self.level:g}": max(values)
                for name, values in stated.items() if None not in values}

    def describe(self) -> str:
        """One line for the start-up log."""
        if self.kind == "quantile":
            return "pose_with_covariance carries the 95%-quantile covariance (covariance:=quantile)"
        shown = ", ".join(f"{name} {value:.2f}" for name, value in self.thresholds().items())
        missing = (f"; {', '.join(self.unfitted)} answers carry no covariance fit (a file from before the fits: "
                   "export again from a checkpoint trained since) and go out with the 95%-quantile covariance"
                   ) if self.unfitted else ""
        unplanar = sorted(source for source, fit in self.fits.items()
                          if fit is not None and PLANAR not in fit.thresholds)
        missing += (f"; {', '.join(unplanar)} answers' fits state no (x, y, yaw) threshold (files from before them: "
                    "export again), so none is stated") if unplanar else ""
        return f"pose_with_covariance carries the variance-matched covariance ({shown or 'no thresholds'}){missing}"
