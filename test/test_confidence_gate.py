"""The confidence gate and the bounds on a published sigma, without ROS."""
import math

import numpy as np

from eposenet_core.runtime.uncertainty import SIGMA_BOUNDS, covariance_6x6
from eposenet_ros.confidence_gate import ConfidenceGate


def test_the_gate_passes_frames_at_or_below_both_limits_and_a_zero_limit_is_off():
    gate = ConfidenceGate(0.5, 0.2)
    assert gate.passes(np.array([0.5, 0.2])) and gate.passes(np.array([0.1, 0.01]))
    assert not gate.passes(np.array([0.51, 0.1])) and not gate.passes(np.array([0.1, 0.21]))
    assert not gate.passes(np.array([math.nan, 0.1]))  # an undefined sigma is not confident
    assert ConfidenceGate(0.0, 0.2).passes(np.array([1e3, 0.1]))  # position limit off
    assert not ConfidenceGate().enabled and ConfidenceGate().passes(np.array([1e3, 3.0]))
    assert ConfidenceGate(0.5, 0.2).passes(None)  # a model without uncertainty has nothing to gate on


def test_every_published_covariance_is_finite_positive_definite_and_bounded():
    (_, high_t), (_, high_q) = SIGMA_BOUNDS
    for sigma in ([0.0, 0.0], [-1.0, 1e-12], [math.nan, math.inf], [1e9, 1e9], [0.3, 0.05]):
        covariance = covariance_6x6(np.array(sigma))
        eigenvalues = np.linalg.eigvalsh(covariance)
        assert np.all(np.isfinite(covariance)) and eigenvalues.min() > 0, sigma
        assert covariance[0, 0] <= high_t ** 2 and covariance[3, 3] <= high_q ** 2
    assert np.allclose(covariance_6x6(np.array([0.3, 0.05])), np.diag([0.09] * 3 + [0.0025] * 3))
    assert covariance_6x6(np.array([math.nan, 0.1]))[0, 0] == high_t ** 2  # the most unsure, not the least
