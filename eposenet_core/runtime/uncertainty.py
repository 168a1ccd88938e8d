"""Per-frame pose uncertainty: from the network's log-scales to calibrated standard deviations.

A model trained with ``--uncertainty`` predicts, per image, the paper's ``s_t``
and ``s_q`` (the learned-weights loss made per frame). At the loss minimum
``exp(s_t)`` is the expected position error norm [m] and ``exp(s_q)`` the
expected quaternion distance (about half the rotation angle), so both are
scales up to one constant each. Those constants are fitted on the validation
split by maximum likelihood of an isotropic 3-D Gaussian (position error
vector, rotation-error vector), which makes ``sigma = factor * exp(s)`` the
per-axis standard deviation that a covariance needs. numpy only: the node
uses it with onnxruntime.
"""
from __future__ import annotations

import math
from typing import Any, Dict, Optional

import numpy as np

# P(|x| <= k) for x ~ N(0, I_3): the nominal coverage of the k-sigma ball of a 3-D isotropic Gaussian.
CHI3_COVERAGE = {1: 0.198748, 2: 0.738536, 3: 0.970709}


def raw_scales(log_scale: np.ndarray) -> np.ndarray:
    """exp of the network's log-scales [B, 2] (position, orientation), clipped to stay finite."""
    return np.exp(np.clip(np.asarray(log_scale, dtype=np.float64), -30.0, 30.0))


def fit_factor(errors: np.ndarray, scales: np.ndarray) -> float:
    """Maximum-likelihood factor k of sigma = k * scale for 3-D isotropic Gaussian errors of norm ``errors``."""
    errors, scales = np.asarray(errors, np.float64), np.asarray(scales, np.float64)
    keep = np.isfinite(errors) & np.isfinite(scales) & (scales > 0)
    if not np.any(keep):
        raise ValueError("no finite validation errors to calibrate the uncertainty on")
    return float(math.sqrt(np.mean((errors[keep] / scales[keep]) ** 2) / 3.0))


def fit_calibration(position_error_m: np.ndarray, orientation_error_rad: np.ndarray,
                    scales: np.ndarray) -> Dict[str, float]:
    """Position and orientation factors fitted on validation errors and uncalibrated scales [B, 2]
    (``raw_scales`` of the network's log-scales)."""
    return {"position": fit_factor(position_error_m, scales[:, 0]),
            "orientation": fit_factor(orientation_error_rad, scales[:, 1])}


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
    return factors


def calibrated_sigma(log_scale: Optional[np.ndarray], calibration: Optional[Dict[str, float]]) -> Optional[np.ndarray]:
    """Per-axis standard deviations [B, 2]: position [m], orientation [rad]; None without uncertainty.
    Without a calibration the raw scales (what validation fits the calibration on)."""
    if log_scale is None:
        return None
    factors = np.array([1.0, 1.0]) if not calibration else np.array([calibration["position"],
                                                                     calibration["orientation"]])
    return raw_scales(log_scale) * factors


def covariance_6x6(sigma: np.ndarray) -> np.ndarray:
    """Row-major ROS pose covariance (x, y, z, roll, pitch, yaw) of one frame's sigma (position, orientation)."""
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
