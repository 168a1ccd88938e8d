"""Seed-and-frame statistics for accuracy verdicts: mean +/- std over seeds and bootstrap intervals.

A model's figure is the mean over seeds of its per-seed median error. An
interval resamples both sources of noise: the seeds (independently per model)
and the test frames (shared between two models tested on the same frames, so
a paired comparison is not widened by frame difficulty both models share).
"""
from __future__ import annotations

from typing import Callable, Tuple

import numpy as np

RESAMPLES = 2000


def seed_medians(errors: np.ndarray) -> np.ndarray:
    """Per-seed median errors of an array [seeds, frames]."""
    return np.median(np.asarray(errors, dtype=np.float64), axis=1)


def mean_std(errors: np.ndarray) -> Tuple[float, float]:
    """Mean and standard deviation (ddof 1, 0 for one seed) over seeds of the per-seed median errors."""
    medians = seed_medians(errors)
    return float(medians.mean()), float(medians.std(ddof=1)) if len(medians) > 1 else 0.0


def _resampled_figure(errors: np.ndarray, seeds: np.ndarray, frames: np.ndarray) -> float:
    return float(np.median(errors[seeds][:, frames], axis=1).mean())


def bootstrap(a: np.ndarray, b: np.ndarray, combine: Callable[[float, float], float], paired_frames: bool,
              resamples: int = RESAMPLES, seed: int = 0) -> Tuple[float, float, float]:
    """``combine(figure(a), figure(b))`` and its 95% percentile interval; ``a``, ``b`` are [seeds, frames]."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    rng = np.random.default_rng(seed)
    estimate = combine(float(seed_medians(a).mean()), float(seed_medians(b).mean()))
    values = np.empty(resamples)
    for k in range(resamples):
        frames_a = rng.integers(0, a.shape[1], a.shape[1])
        frames_b = frames_a if paired_frames else rng.integers(0, b.shape[1], b.shape[1])
        values[k] = combine(_resampled_figure(a, rng.integers(0, len(a), len(a)), frames_a),
                            _resampled_figure(b, rng.integers(0, len(b), len(b)), frames_b))
    low, high = np.percentile(values, [2.5, 97.5])
    return estimate, float(low), float(high)


def difference(a: np.ndarray, b: np.ndarray, paired_frames: bool = True) -> Tuple[float, float, float]:
    """figure(a) - figure(b) with its interval: negative means ``a`` has the lower error."""
    return bootstrap(a, b, lambda x, y: x - y, paired_frames)


def ratio(a: np.ndarray, b: np.ndarray, paired_frames: bool = False) -> Tuple[float, float, float]:
    """figure(a) / figure(b) with its interval."""
    return bootstrap(a, b, lambda x, y: x / max(y, 1e-12), paired_frames)


def verdict(low: float, high: float, threshold: float = 0.0) -> str:
    """'held' when the whole interval is below ``threshold`` (the claim's side), 'contradicted' when
    it is entirely above, 'inconclusive' when it straddles it."""
    if high < threshold:
        return "held"
    if low > threshold:
        return "contradicted"
    return "inconclusive"


def interval_text(estimate: float, low: float, high: float, unit: str = "", digits: int = 3) -> str:
    return f"{estimate:+.{digits}f}{unit} [95% {low:+.{digits}f}, {high:+.{digits}f}]"
