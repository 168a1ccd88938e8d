"""The confidence gate and the bounds on a published sigma, without ROS."""
import math

import numpy as np
import pytest

from eposenet_core.runtime.mounting import Mounting
from eposenet_core.runtime.uncertainty import SIGMA_BOUNDS, covariance_6x6
from eposenet_ros.confidence_gate import ConfidenceGate, fused_sigma

# a camera looking forward (optical z along the base's x) from 1 m above and 0.5 m ahead of the base
FORWARD = [0.5, 0.0, 1.0, -0.5, 0.5, -0.5, 0.5]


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


def test_without_a_lever_arm_the_gate_tests_the_camera_sigma_in_either_dimensions():
    sigma = np.array([0.3, 0.05])
    camera = covariance_6x6(sigma)
    assert np.allclose(fused_sigma(camera), sigma) and np.allclose(fused_sigma(camera, "planar"), sigma)
    turned = Mounting.from_parameter([0.0, 0.0, 0.0, -0.5, 0.5, -0.5, 0.5])  # rotated, not displaced
    assert np.allclose(fused_sigma(turned.base_covariance(camera, np.array([1.0, 0, 0, 0]))), sigma)


def test_a_mounting_with_a_lever_arm_changes_the_gates_decision():
    """0.05 m and 0.05 rad at the camera pass a 0.06 m gate; 1.1 m from the base the rotation moves the base
    position too (about sqrt(0.05^2 + (1.1 * 0.05)^2) = 0.074 m), and the same frame is gated."""
    gate = ConfidenceGate(0.06, 0.1)
    camera = covariance_6x6(np.array([0.05, 0.05]))
    assert gate.passes(fused_sigma(camera))
    base = Mounting.from_parameter(FORWARD).base_covariance(camera, np.array([1.0, 0, 0, 0]))
    assert fused_sigma(base)[0] == pytest.approx(math.hypot(0.05, math.hypot(0.5, 1.0) * 0.05), rel=1e-6)
    assert not gate.passes(fused_sigma(base))
    assert fused_sigma(base)[1] == pytest.approx(0.05)  # a rotation is the same rotation at the base


def test_the_planar_gate_ignores_height_and_tilt_and_the_pose_gate_does_not():
    covariance = np.diag([0.01, 0.01, 1.0, 0.5, 0.5, 0.0025])  # sure of x, y, yaw; not of z, roll, pitch
    assert np.allclose(fused_sigma(covariance, "planar"), [0.1, 0.05])
    assert np.allclose(fused_sigma(covariance), [1.0, math.sqrt(0.5)])
    gate = ConfidenceGate(0.2, 0.1)
    assert gate.passes(fused_sigma(covariance, "planar")) and not gate.passes(fused_sigma(covariance))
    correlated = np.eye(6) * 1e-4
    correlated[:2, :2] = [[0.02, 0.018], [0.018, 0.02]]  # 0.038 along x = y: wider than either diagonal entry
    assert fused_sigma(correlated, "planar")[0] == pytest.approx(math.sqrt(0.038))
