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
