"""The covariance of a retrieval-refined pose: the regression's sigma widened by how far the regression and
the retrieved neighbours disagree and by how unlike any training frame the frame looks, calibrated on the
validation frames.

A frame like the training frames is answered alike by the regression and by
the neighbours it is found to look like, and looks like one of them; a frame
from elsewhere (another place, other light, bench/uncertainty.py) mostly
does neither, while the network's own sigma may not notice. Per axis
(position in m, orientation in rad)::

    sigma = factor * sqrt(sigma_regression^2 + (weight * disagreement)^2
                          + (dissimilarity_weight * (1 - similarity))^2)

with ``disagreement`` the distance between the regressed and the looked-up
position (the angle between the orientations) and ``similarity`` the cosine
similarity of the frame's key to its nearest training frame's. On the
validation frames, answered with only the training frames in the database as
a deployment frame is, each axis's pair of weights is the one on a grid with
the lowest Gaussian negative log-likelihood once its factor puts the level's
share of the refined errors inside the level's ball (split conformal, as the
checkpoint's own calibration: runtime/uncertainty.py). Weights 0 keep the
network's sigma, rescaled for the refined pose. With sigma bins
(``eposenet-export --sigma-bins N``) the factor is one per bin of the
uncalibrated sigma (Mondrian conformal, runtime/uncertainty.py's SigmaBins).
See docs/node.md, "Covariance".
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any, Dict, Optional, Tuple

import numpy as np

from .. import geometry
from .uncertainty import DEFAULT_LEVEL, CovarianceFit, SigmaBins, conformal_factor, fit_covariance, gaussian_nll
from .vocabulary import Prediction

WEIGHT_GRID = (0.0, 0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)


@dataclass(frozen=True)
class SigmaWidening:
    """Per-axis disagreement and dissimilarity weights and calibration factors of the refined pose's sigma,
    and the covariance fit of that sigma (files from before the dissimilarity term have its weights 0, files
    from before the covariance fits none); with ``bins`` (position, orientation) the factors of the bins of the
    uncalibrated sigma replace the two factors, which stay as the one-factor calibration's."""

    position_weight: float
    orientation_weight: float
    position_factor: float
    orientation_factor: float
    frames: int
    level: float = DEFAULT_LEVEL
    position_dissimilarity_weight: float = 0.0
    orientation_dissimilarity_weight: float = 0.0
    covariance: Optional[CovarianceFit] = None
    bins: Optional[Tuple[SigmaBins, SigmaBins]] = None

    def to_dict(self) -> Dict[str, Any]:
        return {**{k: v for k, v in asdict(self).items() if k not in ("covariance", "bins")},
                **({} if self.covariance is None else {"covariance": self.covariance.to_dict()}),
                **({} if self.bins is None else {"bins": [asdict(b) for b in self.bins]})}

    def bins_array(self) -> np.ndarray:
        """[2, 2 * bins - 1]: each axis's (edges, factors), how a database file carries the bins."""
        return np.stack([b.to_array() for b in self.bins])

    def with_bins_array(self, values: np.ndarray) -> "SigmaWidening":
        """This widening with the bins of :meth:`bins_array`'s ``values`` (ValueError when malformed)."""
        values = np.asarray(values, np.float64)
        if values.ndim != 2 or len(values) != 2:
            raise ValueError("the sigma bins are not one row per axis")
        return replace(self, bins=(SigmaBins.from_array(values[0]), SigmaBins.from_array(values[1])))

    def to_array(self) -> np.ndarray:
        return np.array([self.position_weight, self.orientation_weight, self.position_factor,
                         self.orientation_factor, self.frames, self.level, self.position_dissimilarity_weight,
                         self.orientation_dissimilarity_weight,
                         *([] if self.covariance is None else self.covariance.to_array())], np.float64)

    @classmethod
    def from_array(cls, values: np.ndarray) -> "SigmaWidening":
        values = [float(v) for v in np.asarray(values, np.float64).ravel()]
        if len(values) == 6:  # written before the dissimilarity term
            values += [0.0, 0.0]
        covariance = CovarianceFit.from_array(values[8:]) if len(values) > 8 else None
        t_w, q_w, t_f, q_f, frames, level, t_v, q_v = values[:8]
        if not all(np.isfinite([t_w, q_w, t_f, q_f, t_v, q_v])) or min(t_w, q_w, t_v, q_v) < 0 \
                or min(t_f, q_f) <= 0 or not 0.0 < level < 1.0:
            raise ValueError("the sigma widening in the model file is not finite and positive")
        return cls(t_w, q_w, t_f, q_f, int(frames), level, t_v, q_v, covariance)

    def widened(self, sigma: np.ndarray, disagreement_: np.ndarray,
                dissimilarity: Optional[np.ndarray] = None) -> np.ndarray:
        """Sigma [B, 2] of the refined pose from the regression's sigma, the disagreement [B, 2] and the
        dissimilarity [B] (1 - the nearest training frame's similarity; None: 0)."""
        weights = np.array([self.position_weight, self.orientation_weight])
        unlike = np.array([self.position_dissimilarity_weight, self.orientation_dissimilarity_weight])
        dissimilarity = np.zeros(len(sigma)) if dissimilarity is None else np.asarray(dissimilarity, np.float64)
        raw = np.sqrt(np.asarray(sigma, np.float64) ** 2 + (weights * disagreement_) ** 2
                      + (unlike * dissimilarity[:, None]) ** 2)
        if self.bins is None:
            return np.array([self.position_factor, self.orientation_factor]) * raw
        return np.stack([b.factor(raw[:, axis]) for axis, b in enumerate(self.bins)], axis=1) * raw


def disagreement(regression: Prediction, positions: np.ndarray, quaternions: np.ndarray) -> np.ndarray:
    """[B, 2]: distance [m] between the regressed and looked-up positions, angle [rad] between orientations."""
    return np.stack([geometry.position_error(regression.position, positions),
                     np.radians(geometry.orientation_error_deg(regression.quaternion, quaternions))], axis=1)


def fit_widening(sigma: np.ndarray, disagreement_: np.ndarray, errors: np.ndarray,
                 dissimilarity: Optional[np.ndarray] = None, planar: Optional[np.ndarray] = None,
                 level: float = DEFAULT_LEVEL, bins: int = 1) -> SigmaWidening:
    """The widening that best fits the refined pose's validation ``errors`` [B, 2] (m, rad); without
    ``dissimilarity`` [B] its weights stay 0; ``planar`` and ``bins`` as :func:`calibrated_widening` takes
    them."""
    unlike = np.zeros(len(errors)) if dissimilarity is None else np.asarray(dissimilarity, np.float64)
    unlike_grid = (0.0,) if dissimilarity is None else WEIGHT_GRID
    fitted = []
    for axis in (0, 1):
        best = None
        for weight in WEIGHT_GRID:
            for unlike_weight in unlike_grid:
                raw = np.sqrt(sigma[:, axis] ** 2 + (weight * disagreement_[:, axis]) ** 2
                              + (unlike_weight * unlike) ** 2)
                nll = gaussian_nll(errors[:, axis], conformal_factor(errors[:, axis], raw, level) * raw)
                if best is None or nll < best[0]:
                    best = (nll, weight, unlike_weight)
        fitted.append(best)
    weights = SigmaWidening(fitted[0][1], fitted[1][1], 1.0, 1.0, 0, level, fitted[0][2], fitted[1][2])
    return calibrated_widening(weights, sigma, disagreement_, errors, unlike, planar, bins)


def calibrated_widening(widening: SigmaWidening, sigma: np.ndarray, disagreement_: np.ndarray, errors: np.ndarray,
                        dissimilarity: Optional[np.ndarray] = None, planar: Optional[np.ndarray] = None,
                        bins: int = 1) -> SigmaWidening:
    """``widening``'s weights with factors and covariance fit calibrated on these frames' refined ``errors``
    [B, 2] (m, rad): the frames that fitted the weights, or a calibration split of their own; with their
    ``planar`` errors [B, 2] (geometry.planar_error) the fit states (x, y, yaw) thresholds too; with ``bins``
    above 1 a factor per bin of the uncalibrated sigma on each axis (SigmaBins; ValueError for too few
    frames)."""
    weights = replace(widening, position_factor=1.0, orientation_factor=1.0, bins=None)
    raw = weights.widened(sigma, disagreement_, dissimilarity)
    factors = [conformal_factor(errors[:, axis], raw[:, axis], widening.level) for axis in (0, 1)]
    out = replace(weights, position_factor=factors[0], orientation_factor=factors[1], frames=int(len(errors)))
    if bins > 1:
        out = replace(out, bins=tuple(SigmaBins.fit(errors[:, axis], raw[:, axis], bins, widening.level)
                                      for axis in (0, 1)))
    return replace(out, covariance=fit_covariance(errors, out.widened(sigma, disagreement_, dissimilarity), planar))
