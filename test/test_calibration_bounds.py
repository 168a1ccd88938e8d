"""The calibration bounds of bench/uncertainty.py against error samples whose shape is known."""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))

from calibration_bounds import best_gap, confident_half_ratio, error_shape, largest_gap, shaped_errors  # noqa: E402

RNG = np.random.default_rng(3)
FRAMES = 1500
SCALES = np.exp(RNG.normal(0.0, 0.5, FRAMES))  # per-frame scales, known to the calibration


def test_gaussian_errors_can_be_calibrated_at_every_level_and_heavy_tails_cannot():
    gaussian = np.linalg.norm(RNG.normal(size=(FRAMES, 3)), axis=1) * 1.7  # the right factor is 1.7
    assert largest_gap(gaussian, 1.7) < 0.03
    assert best_gap(gaussian) <= largest_gap(gaussian, 1.7)
    assert best_gap(gaussian) < 0.03
    # multivariate Student-t with 2 degrees of freedom: a Gaussian scaled by a random factor per frame
    mixing = np.sqrt(2.0 / RNG.chisquare(2.0, FRAMES))
    heavy = np.linalg.norm(RNG.normal(size=(FRAMES, 3)), axis=1) * mixing
    assert best_gap(heavy) > 0.05


def test_best_gap_is_below_every_factor_s_gap():
    heavy = np.linalg.norm(RNG.standard_t(3, size=(FRAMES, 3)), axis=1)
    bound = best_gap(heavy)
    assert all(bound <= largest_gap(heavy, f) + 1e-12 for f in np.linspace(0.05, 5.0, 200))
    assert any(abs(bound - largest_gap(heavy, f)) < 0.01 for f in np.linspace(0.05, 5.0, 200))


def test_a_fitted_shape_calibrates_anisotropic_errors_that_a_ball_cannot():
    vectors = RNG.normal(size=(FRAMES, 3)) * [3.0, 1.0, 0.2] * SCALES[:, None]
    assert best_gap(np.linalg.norm(vectors, axis=1) / SCALES) > 0.05
    shape = error_shape(vectors, SCALES)
    assert abs(np.trace(shape) - 3.0) < 1e-9
    assert np.allclose(np.diag(shape), 3.0 * np.array([9.0, 1.0, 0.04]) / 10.04, rtol=0.1)
    assert best_gap(shaped_errors(vectors, SCALES, shape)) < 0.03
    assert best_gap(shaped_errors(vectors, SCALES, np.diag([0.04, 1.0, 9.0]))) > 0.05  # the wrong shape fails


def test_the_confident_half_bound_is_the_best_ranking():
    errors = np.abs(RNG.normal(size=FRAMES))  # half-normal: q25 / q50 = 0.319 / 0.674
    assert abs(confident_half_ratio(errors, errors) - 0.319 / 0.674) < 0.05
    assert abs(confident_half_ratio(errors, RNG.random(FRAMES)) - 1.0) < 0.1  # an uninformative score
    assert all(confident_half_ratio(errors, errors) <= confident_half_ratio(errors, errors + RNG.normal(0, w, FRAMES))
               for w in (0.1, 0.5, 2.0))
