"""What any calibration of a per-frame sigma could reach: the bounds bench/uncertainty.py sets beside its
coverage figures.

A calibration multiplies the raw scales by one factor; whether any factor can
put the nominal share of a Gaussian's frames inside the 1-, 2- and 3-sigma
balls at once depends only on the shape of the errors over their scales. The
bound fits that factor on the evaluated frames themselves, so no calibration
(which never sees them) does better. A 3x3 map-frame shape of the error
vectors is the one other degree of freedom a published covariance has. How
far a sigma's ranking can shrink the error of the confident half is bounded by
ranking the frames by their own errors.
"""
from __future__ import annotations

import numpy as np

from eposenet_core.runtime.uncertainty import CHI3_COVERAGE


def largest_gap(normalised: np.ndarray, factor: float) -> float:
    """The largest gap, over k = 1, 2, 3, between the share of ``normalised`` errors inside ``factor`` times k
    and the nominal coverage of the k-sigma ball."""
    return max(abs(float(np.mean(normalised <= k * factor)) - v) for k, v in CHI3_COVERAGE.items())


def best_gap(normalised: np.ndarray) -> float:
    """The smallest :func:`largest_gap` that any one factor reaches on ``normalised``: what a calibration could
    do at best, fitted on these very frames (the coverages only change where a factor times k meets an error)."""
    candidates = np.concatenate([[0.0], *(normalised / k for k in CHI3_COVERAGE)])
    return min(largest_gap(normalised, f) for f in np.unique(candidates))


def error_shape(vectors: np.ndarray, raw: np.ndarray) -> np.ndarray:
    """The 3x3 shape (trace 3) of map-frame error ``vectors`` over their raw scales: the covariance of an
    anisotropic Gaussian up to its scale."""
    scaled = vectors / raw[:, None]
    shape = scaled.T @ scaled / len(scaled)
    return 3.0 * shape / np.trace(shape)


def shaped_errors(vectors: np.ndarray, raw: np.ndarray, shape: np.ndarray) -> np.ndarray:
    """Mahalanobis norms of error ``vectors`` under ``shape`` times the squared raw scales."""
    return np.sqrt(np.einsum("bi,ij,bj->b", vectors, np.linalg.inv(shape), vectors)) / raw


def confident_half_ratio(errors: np.ndarray, scores: np.ndarray) -> float:
    """Median error of the frames whose score is at most the median score, over the median error of all;
    ``scores`` = ``errors`` gives the bound no sigma beats."""
    errors, scores = np.asarray(errors, np.float64), np.asarray(scores, np.float64)
    return float(np.median(errors[scores <= np.median(scores)]) / np.median(errors))
