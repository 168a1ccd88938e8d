"""Per-frame pose uncertainty: from the network's log-scales to calibrated standard deviations.

A model trained with ``--uncertainty`` predicts, per image, the paper's ``s_t``
and ``s_q`` (the learned-weights loss made per frame). At the loss minimum
``exp(s_t)`` is the expected position error norm [m] and ``exp(s_q)`` the
expected quaternion distance (about half the rotation angle), so both are
scales up to one constant each. Those constants are fitted on the validation
split so that ``sigma = factor * exp(s)`` is the per-axis standard deviation
of an isotropic 3-D Gaussian (position error vector, rotation-error vector)
that a covariance needs. By default the fit is split conformal at the level a
Mahalanobis gate or a 95% ellipse uses: the share ``level`` of the validation
frames lies inside the ``level`` ball of that Gaussian, with the finite-sample
correction that makes it a guarantee on exchangeable new frames
(docs/node.md, "Covariance"); maximum likelihood, which heavy tails pull off
at exactly those levels, stays an option. numpy only: the node uses it with
onnxruntime.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, Optional, Sequence, Tuple

import numpy as np

CALIBRATIONS = ("conformal", "ml")
DEFAULT_LEVEL = 0.95  # robot_localization's rejection thresholds and the 95% ellipse sit here
COVARIANCES = ("variance", "quantile")  # what pose_with_covariance carries (docs/node.md, "Covariance")
REJECTION_LEVELS = (0.9, 0.95, 0.99)  # the levels a model file states rejection thresholds at
# 3-D, 3-D, both together (6-D) and (x, y, yaw), what a planar consumer fuses; files from before the last
# state no planar thresholds
REJECTION_DIMENSIONS = ("position", "orientation", "pose", "planar")
PLANAR = REJECTION_DIMENSIONS[-1]


def chi3_coverage(radius: float) -> float:
    """P(|x| <= radius) for x ~ N(0, I_3): the chi distribution with 3 degrees of freedom."""
    return math.erf(radius / math.sqrt(2.0)) - math.sqrt(2.0 / math.pi) * radius * math.exp(-0.5 * radius * radius)


def chi3_radius(level: float) -> float:
    """The radius of the ball that holds ``level`` of N(0, I_3), e.g. 2.796 for 0.95 (bisection)."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"a coverage level must lie in (0, 1), not {level}")
    low, high = 0.0, 40.0
    for _ in range(100):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if chi3_coverage(middle) < level else (low, middle)
    return 0.5 * (low + high)


# calibration frames from which a conformal sigma's coverage varies by about +/-2.5 points at 95%, no warning
CALIBRATION_FRAMES = 200
# the nominal coverage of the k-sigma ball of a 3-D isotropic Gaussian, k = 1, 2, 3
CHI3_COVERAGE = {k: chi3_coverage(k) for k in (1, 2, 3)}


def frames_needed(level: float) -> int:
    """Fewest calibration frames for which split conformal at ``level`` has a score to pick: ceil((n + 1)
    level) <= n."""
    return math.ceil(level / (1.0 - level) - 1e-9)


def coverage_range(frames: int, level: float = DEFAULT_LEVEL, spread: float = 0.9) -> Tuple[float, float]:
    """The central ``spread`` range of the share of new frames inside the ``level`` ball when split conformal
    calibrates on ``frames`` frames: that share is Beta(k, frames + 1 - k), k = min(frames, ceil((frames + 1)
    level)), over the draws of the calibration frames (Angelopoulos & Bates 2021, section 3.2)."""
    rank = min(frames, math.ceil((frames + 1) * level - 1e-9))

    def below(x: float) -> float:  # P(Beta(rank, frames + 1 - rank) <= x) = P(Binomial(frames, x) >= rank)
        if x <= 0.0 or x >= 1.0:
            return float(x >= 1.0)
        return sum(math.exp(math.lgamma(frames + 1) - math.lgamma(j + 1) - math.lgamma(frames - j + 1)
                            + j * math.log(x) + (frames - j) * math.log1p(-x)) for j in range(rank, frames + 1))

    def quantile(q: float) -> float:
        low, high = 0.0, 1.0
        for _ in range(60):
            middle = 0.5 * (low + high)
            low, high = (middle, high) if below(middle) < q else (low, middle)
        return 0.5 * (low + high)

    return quantile(0.5 - spread / 2), quantile(0.5 + spread / 2)


def calibration_warning(frames: int, level: float = DEFAULT_LEVEL) -> Optional[str]:
    """What a conformal calibration on ``frames`` frames cannot promise, in one line, or None from
    :data:`CALIBRATION_FRAMES` on.

    Below :func:`frames_needed` there is no guarantee; until the corrected rank falls below the largest error
    (2 * frames_needed + 1 frames: 39 at 95%), the largest calibration error sets sigma and more than ``level``
    of new frames fall inside its ball (bench/RESULTS.md: 0.99 at 95% on 37 frames). Beyond, the share still
    varies with the frames drawn (:func:`coverage_range`)."""
    if frames >= CALIBRATION_FRAMES:
        return None
    needed = frames_needed(level)
    low, high = coverage_range(frames, level)
    wide, narrow = coverage_range(CALIBRATION_FRAMES, level)
    achievable = (f"its {100 * level:.0f}% ball holds {100 * low:.0f}-{100 * high:.0f}% of new frames (9 calibrations "
                  f"in 10; {CALIBRATION_FRAMES} frames: {100 * wide:.0f}-{100 * narrow:.0f}%)")
    if frames < needed:
        return (f"{frames} calibration frames are too few to calibrate sigma at {100 * level:.0f}% (split conformal "
                f"needs {needed}): the largest calibration error sets it, with no coverage guarantee")
    if math.ceil((frames + 1) * level) >= frames:
        return (f"{frames} calibration frames calibrate sigma at {100 * level:.0f}% only through their largest "
                f"error, so more than {100 * level:.0f}% of new frames will fall inside its ball (sigma too large): "
                f"{achievable}")
    return f"{frames} calibration frames calibrate sigma at {100 * level:.0f}% loosely: {achievable}"


def raw_scales(log_scale: np.ndarray) -> np.ndarray:
    """exp of the network's log-scales [B, 2] (position, orientation), clipped to stay finite."""
    return np.exp(np.clip(np.asarray(log_scale, dtype=np.float64), -30.0, 30.0))


def normalised_errors(errors: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """Error norms over their scales, for the frames where both are finite and the scale positive."""
    errors, scales = np.asarray(errors, np.float64), np.asarray(scales, np.float64)
    keep = np.isfinite(errors) & np.isfinite(scales) & (scales > 0)
    if not np.any(keep):
        raise ValueError("no finite validation errors to calibrate the uncertainty on")
    return errors[keep] / scales[keep]


def fit_factor(errors: np.ndarray, scales: np.ndarray) -> float:
    """Maximum-likelihood factor k of sigma = k * scale for 3-D isotropic Gaussian errors of norm ``errors``."""
    return float(math.sqrt(np.mean(normalised_errors(errors, scales) ** 2) / 3.0))


def conformal_factor(errors: np.ndarray, scales: np.ndarray, level: float = DEFAULT_LEVEL) -> float:
    """Split-conformal factor k: with sigma = k * scale, the ``level`` ball of N(0, sigma^2 I_3) holds the
    ceil((n + 1) level)-th smallest normalised error of the n frames, so it holds at least ``level`` of new
    frames exchangeable with them. With fewer than :func:`frames_needed` frames the largest is used (and
    the guarantee is gone: the trainer warns)."""
    return rank_quantile(normalised_errors(errors, scales), level) / chi3_radius(level)


def rank_quantile(scores: np.ndarray, level: float) -> float:
    """The ceil((n + 1) level)-th smallest of n scores (the largest when there are too few): a quantile that
    holds at least ``level`` of new scores exchangeable with them (split conformal)."""
    scores = np.sort(np.asarray(scores, np.float64))
    return float(scores[min(math.ceil((len(scores) + 1) * level), len(scores)) - 1])


@dataclass(frozen=True)
class SigmaBins:
    """Split-conformal factors per bin of the uncalibrated scale (Mondrian conformal): the frames whose scale
    falls between two ``edges`` get their bin's factor, fitted on the calibration frames of that bin alone, so
    each bin's ``level`` ball holds about ``level`` of its new frames (about: the edges are the same frames'
    quantiles), the most confident bin's too. One factor for
    every frame holds it only on average: where the scale spreads more than the errors, the least sure frames
    are over-covered and the most confident, those a gate or a seed keeps, under-covered (docs/node.md,
    "Covariance")."""

    edges: Tuple[float, ...]  # ascending: bin b holds the scales in [edges[b - 1], edges[b])
    factors: Tuple[float, ...]  # one more than the edges

    def factor(self, scales: np.ndarray) -> np.ndarray:
        """Each scale's bin factor."""
        return np.asarray(self.factors)[np.searchsorted(np.asarray(self.edges), scales, side="right")]

    def to_array(self) -> np.ndarray:
        """(edges, factors): 2 * bins - 1 values."""
        return np.array([*self.edges, *self.factors], np.float64)

    @classmethod
    def from_array(cls, values: Sequence[float]) -> "SigmaBins":
        """Inverse of :meth:`to_array`; ValueError for values that bin nothing or not in order."""
        values = [float(v) for v in np.asarray(values, np.float64).ravel()]
        bins = (len(values) + 1) // 2
        edges, factors = tuple(values[:bins - 1]), tuple(values[bins - 1:])
        if len(values) % 2 == 0 or not all(math.isfinite(v) for v in values) or min(factors) <= 0 \
                or list(edges) != sorted(edges):
            raise ValueError("the sigma bins are not ascending edges and finite positive factors")
        return cls(edges, factors)

    @classmethod
    def fit(cls, errors: np.ndarray, scales: np.ndarray, bins: int, level: float = DEFAULT_LEVEL) -> "SigmaBins":
        """``bins`` bins of equal frame counts (edges at the quantiles of the frames' ``scales``), each with its
        :func:`conformal_factor`; ValueError where a bin would hold fewer frames than split conformal needs at
        ``level`` (:func:`frames_needed`)."""
        if bins < 1:
            raise ValueError(f"sigma bins must be 1 or more, not {bins}")
        errors, scales = np.asarray(errors, np.float64), np.asarray(scales, np.float64)
        keep = np.isfinite(errors) & np.isfinite(scales) & (scales > 0)
        errors, scales = errors[keep], scales[keep]
        edges = tuple(float(e) for e in np.quantile(scales, np.arange(1, bins) / bins)) if len(scales) else ()
        which = np.searchsorted(np.asarray(edges), scales, side="right")
        counts = np.bincount(which, minlength=bins)
        needed = frames_needed(level)
        if counts.min() < needed:
            raise ValueError(f"{len(scales)} calibration frames leave {counts.min()} in the smallest of {bins} sigma "
                             f"bins, and a conformal factor at {100 * level:g}% needs {needed} in each: give fewer "
                             "bins or more calibration frames (--calibration-frames)")
        return cls(edges, tuple(conformal_factor(errors[which == b], scales[which == b], level) for b in range(bins)))


@dataclass(frozen=True)
class CovarianceFit:
    """How a calibrated (quantile) sigma becomes the covariance an EKF weighs, and the Mahalanobis gate that
    goes with it, fitted on validation errors.

    ``variance_ratio`` (position, orientation) scales the published 95%-quantile sigma to the variance-matched
    one: squared error over sigma^2 averages 3 per axis (the maximum-likelihood factor). ``thresholds`` holds,
    per dimension set of :data:`REJECTION_DIMENSIONS` and level of :data:`REJECTION_LEVELS`, the Mahalanobis
    distance under the variance-matched covariance that the level's share of new frames stays within:
    robot_localization's ``pose0_rejection_threshold`` (docs/node.md, "Covariance"). The planar set is
    missing from fits made before it."""

    variance_ratio: Tuple[float, float]
    thresholds: Dict[str, Tuple[float, ...]]
    frames: int

    def variance_sigma(self, sigma: np.ndarray) -> np.ndarray:
        """The variance-matched sigma (position [m], orientation [rad]) of a quantile ``sigma``."""
        return np.asarray(sigma, np.float64) * np.asarray(self.variance_ratio)

    @property
    def dimensions(self) -> Tuple[str, ...]:
        """The dimension sets this fit states thresholds for (no planar one in a fit from before it)."""
        return tuple(name for name in REJECTION_DIMENSIONS if name in self.thresholds)

    def threshold(self, dimensions: str, level: float) -> Optional[float]:
        """The Mahalanobis distance that holds ``level`` of new frames over ``dimensions`` (None for the planar
        set of a fit made before it)."""
        if level not in REJECTION_LEVELS:
            raise ValueError(f"rejection thresholds are stated at {REJECTION_LEVELS}, not {level}")
        stated = self.thresholds.get(dimensions)
        return None if stated is None else stated[REJECTION_LEVELS.index(level)]

    def to_array(self) -> np.ndarray:
        """(ratios, frames, thresholds by dimension set and level): how a database file carries it."""
        return np.array([*self.variance_ratio, self.frames,
                         *[t for name in self.dimensions for t in self.thresholds[name]]], np.float64)

    @classmethod
    def from_array(cls, values: Sequence[float]) -> "CovarianceFit":
        values = [float(v) for v in np.asarray(values, np.float64).ravel()]
        levels = len(REJECTION_LEVELS)
        sets = (len(values) - 3) / levels
        if sets not in (len(REJECTION_DIMENSIONS) - 1, len(REJECTION_DIMENSIONS)) or not all(
                math.isfinite(v) and v > 0 for v in values):
            raise ValueError("covariance fit not finite and positive, or of another size: export the file again")
        thresholds = {name: tuple(values[3 + i * levels:3 + (i + 1) * levels])
                      for i, name in enumerate(REJECTION_DIMENSIONS[:int(sets)])}
        return cls((values[0], values[1]), thresholds, int(values[2]))

    def to_dict(self) -> Dict[str, Any]:
        return {"variance_ratio": list(self.variance_ratio), "levels": list(REJECTION_LEVELS),
                "thresholds": {k: list(v) for k, v in self.thresholds.items()}, "frames": self.frames}

    @classmethod
    def from_dict(cls, values: Dict[str, Any]) -> "CovarianceFit":
        """The fit a file's metadata carries (ValueError when malformed or of other levels)."""
        try:
            names = [name for name in REJECTION_DIMENSIONS if name != PLANAR or name in values["thresholds"]]
            if [float(v) for v in values["levels"]] != list(REJECTION_LEVELS) or any(
                    len(values["thresholds"][name]) != len(REJECTION_LEVELS) for name in names):
                raise ValueError
            return cls.from_array([*values["variance_ratio"], values["frames"],
                                   *[t for name in names for t in values["thresholds"][name]]])
        except (TypeError, KeyError, ValueError):
            raise ValueError("malformed covariance fit: export the file again") from None


def fit_covariance(errors: np.ndarray, sigma: np.ndarray, planar: Optional[np.ndarray] = None) -> CovarianceFit:
    """The :class:`CovarianceFit` of validation error norms [N, 2] (position [m], orientation [rad]) and
    their calibrated sigmas [N, 2]; the isotropic covariances make a norm all a Mahalanobis distance needs:
    the norms of the x-y position and the yaw error (``planar`` [N, 2], geometry.planar_error) for the
    (x, y, yaw) thresholds, which a fit without them does not state."""
    errors, sigma = np.asarray(errors, np.float64), np.asarray(sigma, np.float64)
    planar = None if planar is None else np.asarray(planar, np.float64)
    keep = np.all(np.isfinite(errors) & np.isfinite(sigma) & (sigma > 0), axis=1)
    if planar is not None:
        keep &= np.all(np.isfinite(planar), axis=1)
    if not np.any(keep):
        raise ValueError("no finite validation errors to fit the covariance on")
    errors, sigma = errors[keep], sigma[keep]
    ratio = tuple(max(fit_factor(errors[:, axis], sigma[:, axis]), 1e-12) for axis in (0, 1))
    squared = (errors / (sigma * np.asarray(ratio))) ** 2
    by_dimensions = {"position": squared[:, 0], "orientation": squared[:, 1], "pose": squared.sum(axis=1)}
    if planar is not None:
        by_dimensions[PLANAR] = np.sum((planar[keep] / (sigma * np.asarray(ratio))) ** 2, axis=1)
    thresholds = {name: tuple(max(math.sqrt(rank_quantile(d, level)), 1e-12) for level in REJECTION_LEVELS)
                  for name, d in by_dimensions.items()}
    return CovarianceFit(ratio, thresholds, int(len(errors)))


def fit_calibration(position_error_m: np.ndarray, orientation_error_rad: np.ndarray, scales: np.ndarray,
                    method: str = "conformal", level: float = DEFAULT_LEVEL,
                    planar: Optional[np.ndarray] = None) -> Dict[str, Any]:
    """Position and orientation factors fitted on validation errors and uncalibrated scales [B, 2]
    (``raw_scales`` of the network's log-scales), with how they were fitted and the covariance fit of the
    sigma they give (:func:`fit_covariance`, with the ``planar`` errors where given)."""
    if method not in CALIBRATIONS:
        raise ValueError(f"unknown calibration '{method}' (choose from {', '.join(CALIBRATIONS)})")

    def fit(errors: np.ndarray, raw: np.ndarray) -> float:
        return conformal_factor(errors, raw, level) if method == "conformal" else fit_factor(errors, raw)

    factors = {"position": fit(position_error_m, scales[:, 0]), "orientation": fit(orientation_error_rad, scales[:, 1])}
    errors = np.stack([position_error_m, orientation_error_rad], axis=1)
    covariance = fit_covariance(errors, scales * np.array([factors["position"], factors["orientation"]]), planar)
    return {**factors, "method": method, **({"level": level} if method == "conformal" else {}),
            "frames": int(len(np.asarray(position_error_m))), "covariance": covariance.to_dict()}


def calibration_covariance(metadata: Dict[str, Any]) -> Optional[CovarianceFit]:
    """The covariance fit of a model file's regressed sigma, or None (no uncertainty, or a file from before
    the fits)."""
    fitted = (metadata.get("uncertainty_calibration") or {}).get("covariance") if metadata.get("uncertainty") else None
    return None if fitted is None else CovarianceFit.from_dict(fitted)


def checked_calibration(metadata: Dict[str, Any]) -> Optional[Dict[str, float]]:
    """A model file's calibration factors, or None for a model without per-frame uncertainty.

    A model with uncertainty whose calibration is missing or not finite and positive is refused (ValueError):
    its sigmas would otherwise go out uncalibrated without anyone noticing.
    """
    if not metadata.get("uncertainty"):
        return None
    calibration = metadata.get("uncertainty_calibration")
    try:
        factors = {key: float(calibration[key]) for key in ("position", "orientation")}
    except (TypeError, KeyError, ValueError):
        raise ValueError("the model predicts per-frame uncertainty but carries no calibration of it; export it "
                         "again from a checkpoint of its training run") from None
    if not all(math.isfinite(v) and v > 0 for v in factors.values()):
        raise ValueError(f"the model's uncertainty calibration {factors} is not finite and positive; export it "
                         "again from a checkpoint of its training run")
    if "covariance" in calibration:
        try:
            CovarianceFit.from_dict(calibration["covariance"])
        except ValueError as exc:
            raise ValueError(f"the model's uncertainty calibration carries a {exc}") from None
    return factors


def calibrated_sigma(log_scale: Optional[np.ndarray], calibration: Optional[Dict[str, float]]) -> Optional[np.ndarray]:
    """Per-axis standard deviations [B, 2]: position [m], orientation [rad]; None without uncertainty.
    Without a calibration the raw scales (what validation fits the calibration on)."""
    if log_scale is None:
        return None
    factors = np.array([1.0, 1.0]) if not calibration else np.array([calibration["position"],
                                                                     calibration["orientation"]])
    return raw_scales(log_scale) * factors


# what a published sigma is kept within: positive definite, and never more unsure than a position 10 km off or a
# rotation error of pi (no rotation is further); a non-finite sigma is the most unsure
SIGMA_BOUNDS = ((1e-6, 1e4), (1e-6, math.pi))


def bounded_sigma(sigma: np.ndarray) -> np.ndarray:
    """``sigma`` (position [m], orientation [rad]) within SIGMA_BOUNDS, non-finite values at the upper bound."""
    (low_t, high_t), (low_q, high_q) = SIGMA_BOUNDS
    sigma = np.nan_to_num(np.asarray(sigma, np.float64), nan=np.inf)
    return np.clip(sigma, [low_t, low_q], [high_t, high_q])


def covariance_6x6(sigma: np.ndarray) -> np.ndarray:
    """Row-major ROS pose covariance (x, y, z, roll, pitch, yaw) of one frame's sigma (position, orientation),
    finite and positive definite whatever the sigma (:func:`bounded_sigma`)."""
    sigma = bounded_sigma(sigma)
    return np.diag([sigma[0] ** 2] * 3 + [sigma[1] ** 2] * 3)


def coverage(errors: np.ndarray, sigma: np.ndarray, k: float) -> float:
    """Fraction of frames whose error norm lies inside the k-sigma ball."""
    return float(np.mean(np.asarray(errors) <= k * np.asarray(sigma)))


def gaussian_nll(errors: np.ndarray, sigma: np.ndarray) -> float:
    """Mean negative log-likelihood of error vectors of norm ``errors`` under N(0, sigma^2 I_3).

    Only the norm enters an isotropic density, so per-frame error norms suffice.
    """
    errors, sigma = np.asarray(errors, np.float64), np.asarray(sigma, np.float64)
    return float(np.mean(1.5 * math.log(2.0 * math.pi) + 3.0 * np.log(sigma) + errors ** 2 / (2.0 * sigma ** 2)))


def auroc(negatives: np.ndarray, positives: np.ndarray) -> float:
    """Probability that a random positive scores above a random negative (ties count half)."""
    negatives, positives = np.asarray(negatives, np.float64), np.asarray(positives, np.float64)
    scores = np.concatenate([negatives, positives])
    ranks = np.empty(len(scores))
    order = np.argsort(scores, kind="mergesort")
    ranks[order] = np.arange(1, len(scores) + 1)
    for value in np.unique(scores):  # average ranks over ties
        tied = scores == value
        ranks[tied] = ranks[tied].mean()
    n_pos, n_neg = len(positives), len(negatives)
    return float((ranks[len(negatives):].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))
