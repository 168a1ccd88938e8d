"""Seed-and-frame statistics for accuracy verdicts: mean +/- std over seeds and bootstrap intervals.

A model's figure is the mean over seeds of its per-seed median error. An
interval resamples both sources of noise: the seeds (independently per model)
and the test frames (shared between two models tested on the same frames, so
a paired comparison is not widened by frame difficulty both models share).
With three seeds a bootstrap over seeds underestimates the seed-to-seed
spread (it has few distinct resamples and a (n-1)/n variance), so a
difference's interval is the wider of that bootstrap and Welch's t interval
over the per-seed medians.
"""
from __future__ import annotations

import math
from typing import Callable, Tuple

import numpy as np
import scipy.stats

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
              resamples: int = RESAMPLES, seed: int = 0, paired_seeds: bool = False) -> Tuple[float, float, float]:
    """``combine(figure(a), figure(b))`` and its 95% percentile interval; ``a``, ``b`` are [seeds, frames].

    ``paired_seeds``: row k of both comes from the same trained model (one run answered two ways, say), so
    both take the same resampled seeds; otherwise each model's seeds are resampled on their own.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if paired_seeds and len(a) != len(b):
        raise ValueError(f"seed-paired figures need as many seeds on both sides, not {len(a)} and {len(b)}")
    rng = np.random.default_rng(seed)
    estimate = combine(float(seed_medians(a).mean()), float(seed_medians(b).mean()))
    values = np.empty(resamples)
    for k in range(resamples):
        frames_a = rng.integers(0, a.shape[1], a.shape[1])
        frames_b = frames_a if paired_frames else rng.integers(0, b.shape[1], b.shape[1])
        seeds_a = rng.integers(0, len(a), len(a))
        seeds_b = seeds_a if paired_seeds else rng.integers(0, len(b), len(b))
        values[k] = combine(_resampled_figure(a, seeds_a, frames_a), _resampled_figure(b, seeds_b, frames_b))
    low, high = np.percentile(values, [2.5, 97.5])
    return estimate, float(low), float(high)


def welch_interval(a: np.ndarray, b: np.ndarray) -> Tuple[float, float]:
    """95% Welch t interval of mean(seed medians of a) - mean(seed medians of b); infinite for one seed."""
    ma, mb = seed_medians(a), seed_medians(b)
    if len(ma) < 2 or len(mb) < 2:
        return -math.inf, math.inf
    va, vb = ma.var(ddof=1) / len(ma), mb.var(ddof=1) / len(mb)
    se = math.sqrt(va + vb)
    if se == 0.0:
        return float(ma.mean() - mb.mean()), float(ma.mean() - mb.mean())
    dof = (va + vb) ** 2 / (va ** 2 / (len(ma) - 1) + vb ** 2 / (len(mb) - 1))
    half = float(scipy.stats.t.ppf(0.975, dof)) * se
    return float(ma.mean() - mb.mean() - half), float(ma.mean() - mb.mean() + half)


def paired_t_interval(a: np.ndarray, b: np.ndarray) -> Tuple[float, float]:
    """95% t interval of the mean per-seed difference of medians (seed k of both from one model)."""
    d = seed_medians(a) - seed_medians(b)
    if len(d) < 2:
        return -math.inf, math.inf
    half = float(scipy.stats.t.ppf(0.975, len(d) - 1)) * float(d.std(ddof=1)) / math.sqrt(len(d))
    return float(d.mean() - half), float(d.mean() + half)


def difference(a: np.ndarray, b: np.ndarray, paired_frames: bool = True,
               paired_seeds: bool = False) -> Tuple[float, float, float]:
    """figure(a) - figure(b) with its interval (the wider of the bootstrap and the t interval: Welch's, or
    the paired one for ``paired_seeds``): negative means ``a`` has the lower error."""
    estimate, low, high = bootstrap(a, b, lambda x, y: x - y, paired_frames, paired_seeds=paired_seeds)
    t_low, t_high = paired_t_interval(a, b) if paired_seeds else welch_interval(a, b)
    return estimate, min(low, t_low), max(high, t_high)


def ratio(a: np.ndarray, b: np.ndarray, paired_frames: bool = False,
          paired_seeds: bool = False) -> Tuple[float, float, float]:
    """figure(a) / figure(b) with its interval."""
    return bootstrap(a, b, lambda x, y: x / max(y, 1e-12), paired_frames, paired_seeds=paired_seeds)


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
