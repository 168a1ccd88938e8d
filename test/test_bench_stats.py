"""The statistics behind the benchmark verdicts, against answers known independently (scipy's t tests)."""
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.stats

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))

from stats import bootstrap, difference, paired_t_interval, ratio, verdict, welch_interval  # noqa: E402

RNG = np.random.default_rng(0)


def seeds_of(medians, frames: int = 9):
    """[seeds, frames] errors whose per-seed medians are exactly ``medians``."""
    spread = np.linspace(-0.1, 0.1, frames)
    return np.array([m + spread for m in medians])


def test_welch_interval_is_scipys():
    a, b = [0.50, 0.62, 0.55, 0.71], [0.80, 0.95, 0.70]
    expected = scipy.stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    assert welch_interval(seeds_of(a), seeds_of(b)) == pytest.approx((expected.low, expected.high), abs=1e-9)
    assert welch_interval(seeds_of([0.5]), seeds_of(b)) == (-np.inf, np.inf)


def test_paired_interval_is_scipys_paired_t():
    a, b = [0.50, 0.62, 0.55, 0.71, 0.60], [0.58, 0.69, 0.64, 0.80, 0.66]
    expected = scipy.stats.ttest_rel(a, b).confidence_interval(0.95)
    assert paired_t_interval(seeds_of(a), seeds_of(b)) == pytest.approx((expected.low, expected.high), abs=1e-9)
    # the same pairs treated as independent models: much wider, since the seed spread is shared
    low, high = welch_interval(seeds_of(a), seeds_of(b))
    assert high - low > 3 * (expected.high - expected.low)


def test_seed_paired_bootstrap_sees_a_constant_shift_exactly():
    a = RNG.uniform(0.2, 1.0, size=(5, 40))
    shifted = a + 0.1
    estimate, low, high = bootstrap(a, shifted, lambda x, y: x - y, paired_frames=True, paired_seeds=True)
    assert (estimate, low, high) == pytest.approx((-0.1, -0.1, -0.1), abs=1e-12)
    _, low, high = bootstrap(a, shifted, lambda x, y: x - y, paired_frames=True, paired_seeds=False)
    assert high - low > 0.05  # independent seed resamples blur the same shift
    _, low, high = ratio(a, 2 * a, paired_frames=True, paired_seeds=True)
    assert (low, high) == pytest.approx((0.5, 0.5), abs=1e-12)
    with pytest.raises(ValueError, match="as many seeds"):
        bootstrap(a, a[:3], lambda x, y: x - y, paired_frames=True, paired_seeds=True)


def test_difference_takes_the_wider_of_bootstrap_and_t():
    a, b = seeds_of([0.50, 0.62, 0.55]), seeds_of([0.80, 0.95, 0.70])
    estimate, low, high = difference(a, b)
    t_low, t_high = welch_interval(a, b)
    assert estimate == pytest.approx(np.mean([0.50, 0.62, 0.55]) - np.mean([0.80, 0.95, 0.70]))
    assert low <= t_low and high >= t_high


def test_verdicts_follow_the_interval():
    assert verdict(-0.3, -0.1) == "held"
    assert verdict(0.1, 0.3) == "contradicted"
    assert verdict(-0.1, 0.1) == "inconclusive"
    assert verdict(0.9, 1.1, threshold=1.2) == "held" and verdict(1.3, 1.5, threshold=1.2) == "contradicted"


def test_a_seed_paired_difference_holds_the_hand_computed_paired_t_interval():
    """Per-seed differences -0.08, -0.07, -0.09: mean -0.08, sd 0.01, so the paired t interval is
    -0.08 +/- t(0.975, 2) * 0.01 / sqrt(3) = -0.08 +/- 4.302653 * 0.005774 = [-0.10484, -0.05516]; the
    difference's interval holds it (it takes the wider of that and the bootstrap) and is far narrower than the
    interval of the same figures taken as independent models."""
    a, b = seeds_of([0.50, 0.62, 0.55]), seeds_of([0.58, 0.69, 0.64])
    estimate, low, high = difference(a, b, paired_seeds=True)
    assert estimate == pytest.approx(-0.08)
    assert low <= -0.10484 + 1e-5 and high >= -0.05516 - 1e-5
    assert high < 0  # held: the paired seeds all favour a
    _, unpaired_low, unpaired_high = difference(a, b)
    assert unpaired_high > 0 and (high - low) < 0.5 * (unpaired_high - unpaired_low)
