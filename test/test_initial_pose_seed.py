"""The relocalization seed's two thresholds, each below, at and above a frame's sigma."""
import numpy as np
import pytest

from eposenet_ros.initial_pose_seed import InitialPoseSeed

SIGMA = np.array([0.20, 0.05])  # position [m], orientation [rad]


@pytest.mark.parametrize("limits, taken", [
    ((0.25, 0.06), True), ((0.20, 0.05), True),  # below both limits, and at them
    ((0.19, 0.06), False),  # position above its limit
    ((0.25, 0.049), False),  # orientation above its limit, position well inside
])
def test_a_frame_seeds_only_within_both_limits(limits, taken):
    assert InitialPoseSeed(*limits).take(SIGMA) is taken


def test_the_seed_is_taken_once_and_never_without_a_sigma():
    seed = InitialPoseSeed(1.0, 1.0)
    assert seed.take(None) is False and seed.take(SIGMA) is True and seed.take(SIGMA) is False


def test_arming_sends_the_next_confident_frame_and_tells_the_request():
    seed = InitialPoseSeed(0.25, 0.06)
    assert seed.take(SIGMA)  # the start-up seed
    request = seed.arm()
    assert not seed.take(np.array([0.5, 0.01]))  # too unsure in position
    assert not seed.take(SIGMA, gated=True)  # held back by the confidence gate
    assert not request.done.is_set() and "2 frame(s) arrived" in seed.why_not()
    assert seed.take(SIGMA) and not seed.take(SIGMA)  # one frame per arming
    assert request.wait(0.0).tolist() == SIGMA.tolist()


def test_a_request_that_timed_out_or_was_replaced_sends_nothing_and_says_so():
    seed = InitialPoseSeed(0.25, 0.06)
    first = seed.arm()
    assert first.wait(0.01) is None and seed.why_not() == "no frame with a calibrated sigma arrived"
    second = seed.arm()  # a second call while the first waits
    assert first.done.is_set() and first.sigma is None and not second.done.is_set()
    assert seed.cancel(first) is None and not second.done.is_set()  # the first's timeout leaves the second
    assert seed.cancel(second) is None
    assert second.done.is_set() and not seed.take(SIGMA)  # nothing sent after the call gave up


def test_a_frame_taken_as_the_wait_ends_still_answers_the_request():
    seed = InitialPoseSeed(0.25, 0.06)
    seed.take(SIGMA)
    request = seed.arm()
    assert request.wait(0.0) is None  # timed out ...
    assert seed.take(SIGMA)  # ... as the worker takes a frame for it
    assert seed.cancel(request).tolist() == SIGMA.tolist()


def test_stopping_cancels_a_waiting_request_but_not_the_start_up_seed():
    seed = InitialPoseSeed(0.25, 0.06)
    assert seed.cancel() is None  # a managed node deactivated before its first confident frame
    assert seed.take(SIGMA)  # still seeds once active again
    request = seed.arm()
    seed.cancel()
    assert request.done.is_set() and request.sigma is None and not seed.take(SIGMA)


def heavy_tailed_planar(n: int, seed: int):
    """Error norms [n, 2] (m, rad) and planar errors [n, 2] (x-y m, yaw rad) of frames of raw sigma 1, 85%
    good and 15% off by 4x in every axis: tails a variance-matched covariance's 3 sigma does not hold."""
    rng = np.random.default_rng(seed)
    vectors = rng.normal(size=(n, 6)) * np.where(rng.random(n) < 0.15, 4.0, 1.0)[:, None] * [.1, .1, .1, .02, .02, .02]
    norms = np.stack([np.linalg.norm(vectors[:, :3], axis=1), np.linalg.norm(vectors[:, 3:], axis=1)], 1)
    return norms, np.stack([np.linalg.norm(vectors[:, :2], axis=1), np.abs(vectors[:, 5])], 1)


def inside_three_sigma(planar: np.ndarray, sigma: np.ndarray) -> float:
    """AMCL's test of a seed: x, y inside the 3-sigma circle and yaw within 3 sigma."""
    return float(np.mean(np.all(planar <= 3.0 * sigma, axis=1)))


def test_the_seeds_covariance_holds_the_calibrations_99_percent_in_3_sigma_where_the_published_does_not():
    """On heavy-tailed errors the variance-matched sigma (what pose_with_covariance carries) keeps the truth
    inside AMCL's 3 sigma for well under 99% of new frames; the seed's, widened by the fit's planar 99%
    distance over 3, for at least 99%; a file whose fit states no planar distance seeds with the published
    covariance."""
    from eposenet_core.runtime.uncertainty import PLANAR, fit_covariance
    from eposenet_ros.published_covariance import PublishedCovariance

    norms, planar = heavy_tailed_planar(20000, seed=1)
    fit = fit_covariance(norms, np.ones_like(norms), planar)
    new_norms, new_planar = heavy_tailed_planar(40000, seed=2)
    published = PublishedCovariance("variance", {"refined": fit})
    raw = np.ones(2)
    assert inside_three_sigma(new_planar, published.sigma(raw, "refined")) < 0.97
    seed = published.seed_sigma(raw, "refined")
    assert inside_three_sigma(new_planar, seed) >= 0.99
    assert seed == pytest.approx(fit.variance_sigma(raw) * fit.threshold(PLANAR, 0.99) / 3.0)
    # the quantile covariance is never narrowed for the seed; without planar thresholds nothing changes
    quantile = PublishedCovariance("quantile", {"refined": fit})
    assert np.all(quantile.seed_sigma(raw, "refined") >= quantile.sigma(raw, "refined"))
    before = fit_covariance(norms, np.ones_like(norms))
    assert PublishedCovariance("variance", {"refined": before}).seed_sigma(raw, "refined") == pytest.approx(
        before.variance_sigma(raw))
    assert PublishedCovariance("variance", {"refined": None}).seed_sigma(raw, "refined") == pytest.approx(raw)
