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
