"""The benchmarks score the published covariance frame by frame: with a map the node publishes the geometric
pose's covariance on some frames and the refined pose's on others, each scaled by its own answer's fit, so
the EKF figures take each frame's variance-matched sigma rather than one fit for all."""
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))

from camera_worlds import AMCL_GAUSSIAN, Published, ekf_figures  # noqa: E402
from geometric import published_sigma  # noqa: E402
from eposenet_core.runtime.geometric_pose import GEOMETRIC  # noqa: E402
from eposenet_core.runtime.named_outputs import REFINED  # noqa: E402
from eposenet_core.runtime.uncertainty import PLANAR, REJECTION_DIMENSIONS, REJECTION_LEVELS, CovarianceFit  # noqa: E402
from eposenet_core.runtime.vocabulary import Prediction  # noqa: E402


def gaussian_frames(rng: np.random.Generator, scales: np.ndarray):
    """Error norms [N, 2] (position, orientation) and planar errors [N, 2] (x-y, yaw) of isotropic 3-D
    Gaussian errors with per-frame scales [N, 2]."""
    position = rng.normal(size=(len(scales), 3)) * scales[:, :1]
    turn = rng.normal(size=(len(scales), 3)) * scales[:, 1:]
    norms = np.stack([np.linalg.norm(position, axis=1), np.linalg.norm(turn, axis=1)], axis=1)
    planar = np.stack([np.linalg.norm(position[:, :2], axis=1), np.abs(turn[:, 2])], axis=1)
    return norms, planar


def test_each_frame_weighed_by_its_own_answers_variance_gives_the_gaussian_figures():
    rng = np.random.default_rng(0)
    frames = 20000
    geometric = rng.random(frames) < 0.6  # millimetres where the geometry held, decimetres elsewhere
    scales = np.where(geometric[:, None], [[0.003, 0.002]], [[0.4, 0.2]])
    norms, planar = gaussian_frames(rng, scales)
    stated = {"pose": float(np.sqrt(12.592)), PLANAR: float(np.sqrt(7.815))}  # chi2(0.95) for d = 6 and 3
    quantile = 2.0 * scales  # what a node would gate on; not what the EKF weighs
    figures = ekf_figures(norms, planar, quantile, Published(scales, stated, 1.2 * scales))
    assert figures["pose squared / d"] == pytest.approx(1.0, abs=0.05)
    assert figures[f"{PLANAR} squared / d"] == pytest.approx(1.0, abs=0.05)
    assert figures["pose rejected"] == pytest.approx(0.05, abs=0.01)
    assert figures[f"{PLANAR} rejected at chi"] == pytest.approx(0.05, abs=0.01)
    # AMCL's test of a seed: Gaussian errors' share inside 3 sigma, and more for the seed's wider sigma (the default
    # seed limits let the geometric frames through)
    assert figures["seeds"] == pytest.approx(0.6, abs=0.02)
    assert figures["seeds inside 3 published sigma"] == pytest.approx(AMCL_GAUSSIAN, abs=0.005)
    assert figures["seeds inside 3 sigma"] > AMCL_GAUSSIAN + 0.008
    # one answer's scale for every frame: the refined frames then lie hundreds of sigma out
    fixed = np.broadcast_to([[0.003, 0.002]], scales.shape)
    one = ekf_figures(norms, planar, quantile, Published(fixed, stated, fixed))
    assert one["pose squared / d"] > 100 and one["pose rejected"] > 0.3


def test_the_published_sigma_takes_each_frames_answer_fit_and_the_larger_threshold():
    def fit(ratio: float, threshold: float) -> CovarianceFit:
        return CovarianceFit((ratio, ratio), {name: (threshold,) * len(REJECTION_LEVELS)
                                              for name in REJECTION_DIMENSIONS}, 100)

    fits = {REFINED: fit(0.5, 3.0), GEOMETRIC: fit(2.0, 4.0)}
    sigma = np.array([[0.1, 0.01], [0.2, 0.02], [0.3, 0.03]])
    variants = {GEOMETRIC: Prediction(np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (3, 1)), sigma)}
    outcomes = [SimpleNamespace(accepted=a) for a in (True, False, True)]
    quantile, (variance, stated, seed) = published_sigma(fits, variants, outcomes)
    assert np.allclose(quantile, sigma)
    assert np.allclose(variance, sigma * np.array([[2.0], [0.5], [2.0]]))  # the geometric fit where it went out
    assert stated == {"pose": 4.0, PLANAR: 4.0}
    # the seed's widening by each answer's own planar 99% distance over 3 (4.0 geometric; 3.0 refined: none)
    assert np.allclose(seed, variance * np.array([[4.0 / 3.0], [1.0], [4.0 / 3.0]]))
