"""Pairing frames with a pose stream: linear positions, slerped orientations, dropped gaps."""
import numpy as np
import pytest

from eposenet_core import geometry
from eposenet_core.data.pose_matching import match_poses

MS = 1_000_000


def test_interpolates_between_bracketing_poses():
    stamps = np.array([0, 100 * MS])
    positions = np.array([[0.0, 0, 0], [1.0, 2.0, 0]])
    quats = np.stack([geometry.quaternion_from_axis_angle([0, 0, 1], 0.0),
                      geometry.quaternion_from_axis_angle([0, 0, 1], np.radians(40))])
    m = match_poses(stamps, positions, quats, np.array([25 * MS, 50 * MS]), max_gap_ns=60 * MS)
    assert m.matched.all()
    assert np.allclose(m.positions, [[0.25, 0.5, 0], [0.5, 1.0, 0]])
    angles = geometry.orientation_error_deg(m.quaternions, quats[:1].repeat(2, 0))
    assert np.allclose(angles, [10.0, 20.0])


def test_exact_stamp_takes_that_pose():
    stamps = np.array([0, 10, 20])
    positions = np.array([[0.0, 0, 0], [5.0, 0, 0], [6.0, 0, 0]])
    quats = np.tile([1.0, 0, 0, 0], (3, 1))
    m = match_poses(stamps, positions, quats, np.array([10]), max_gap_ns=0)
    assert m.matched.all() and np.allclose(m.positions, [[5.0, 0, 0]])


def test_frames_far_from_any_pose_are_dropped_and_counted():
    stamps = np.array([0, 100 * MS, 1000 * MS, 1100 * MS])  # a 900 ms hole in the ground truth
    positions = np.arange(12, dtype=float).reshape(4, 3)
    quats = np.tile([1.0, 0, 0, 0], (4, 1))
    queries = np.array([50 * MS, 550 * MS, 1150 * MS, 1400 * MS, -30 * MS])
    m = match_poses(stamps, positions, quats, queries, max_gap_ns=60 * MS)
    assert m.matched.tolist() == [True, False, True, False, True]
    assert m.dropped == 2
    # outside the stream's range but within the gap: held at the end pose, not extrapolated
    assert np.allclose(m.positions[1], positions[3]) and np.allclose(m.positions[2], positions[0])


def test_unsorted_pose_stream_is_sorted_first():
    m = match_poses(np.array([100, 0]), np.array([[1.0, 0, 0], [0.0, 0, 0]]), np.tile([1.0, 0, 0, 0], (2, 1)),
                    np.array([50]), max_gap_ns=100)
    assert np.allclose(m.positions, [[0.5, 0, 0]])


def test_slerp_takes_the_short_way_round():
    q0 = geometry.quaternion_from_axis_angle([0, 0, 1], np.radians(170))
    q1 = geometry.quaternion_from_axis_angle([0, 0, 1], np.radians(-170))
    mid = geometry.slerp(q0, q1, 0.5)
    assert geometry.orientation_error_deg(mid, geometry.quaternion_from_axis_angle([0, 0, 1], np.pi)) \
        == pytest.approx(0.0, abs=1e-6)
