"""Hand-worked cases for rotations, poses, dataset conventions and the error metric."""
import numpy as np
import pytest

from eposenet_core import geometry as g

S = np.sqrt(0.5)
# 90 degrees about x, y, z: (cos 45, sin 45 * axis) and the matrices worked out by hand.
QUARTER_TURNS = {
    "x": (np.array([S, S, 0, 0]), np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])),
    "y": (np.array([S, 0, S, 0]), np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]])),
    "z": (np.array([S, 0, 0, S]), np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]])),
}


def test_identity():
    assert np.allclose(g.quaternion_to_matrix([1, 0, 0, 0]), np.eye(3))
    assert np.allclose(g.matrix_to_quaternion(np.eye(3)), [1, 0, 0, 0])


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_quarter_turns(axis):
    q, m = QUARTER_TURNS[axis]
    assert np.allclose(g.quaternion_to_matrix(q), m)
    assert np.allclose(g.matrix_to_quaternion(m), q)
    assert np.allclose(g.quaternion_from_axis_angle(np.eye(3)["xyz".index(axis)], np.pi / 2), q)


def test_half_turn_is_canonical():
    m = np.diag([1.0, -1.0, -1.0])  # 180 degrees about x: w = 0 branch of Shepperd's method
    q = g.matrix_to_quaternion(m)
    assert np.allclose(np.abs(q), [0, 1, 0, 0])
    assert np.allclose(g.quaternion_to_matrix(q), m)


def test_round_trip_and_w_non_negative():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(200, 4))
    m = g.quaternion_to_matrix(q)
    back = g.matrix_to_quaternion(m)
    assert (back[:, 0] >= 0).all()
    assert np.allclose(np.linalg.norm(back, axis=1), 1)
    assert np.allclose(g.quaternion_to_matrix(back), m, atol=1e-12)


def test_q_and_minus_q_give_zero_error():
    q = g.canonical_quaternion([0.3, -0.5, 0.2, 0.7])
    assert g.orientation_error_deg(q, -q) == pytest.approx(0.0, abs=1e-6)
    # clamping: a dot product a hair above 1 must not give NaN
    assert np.isfinite(g.orientation_error_deg(q * (1 + 1e-12), q))


def test_ten_degree_rotation_gives_ten():
    q = g.quaternion_from_axis_angle([0.2, -1.0, 0.4], np.radians(10))
    assert g.orientation_error_deg(q, [1, 0, 0, 0]) == pytest.approx(10.0, abs=1e-9)
    # and the metric is about relative rotation, not absolute orientation
    base = g.quaternion_from_axis_angle([1, 1, 0], 1.2)
    assert g.orientation_error_deg(g.quaternion_multiply(q, base), base) == pytest.approx(10.0, abs=1e-9)


def test_position_error():
    assert g.position_error([1, 2, 3], [1, 2, 3]) == 0
    assert g.position_error([3, 4, 0], [0, 0, 0]) == pytest.approx(5.0)


def test_pose_inverse_and_composition():
    t = np.array([1.0, 2.0, 3.0])
    q, _ = QUARTER_TURNS["z"]
    t_inv, q_inv = g.pose_inverse(t, q)
    # R_z(90)^T (-t) by hand: (-2, 1, -3)
    assert np.allclose(t_inv, [-2, 1, -3])
    t_id, q_id = g.pose_compose((t, q), (t_inv, q_inv))
    assert np.allclose(t_id, 0, atol=1e-12) and np.allclose(q_id, [1, 0, 0, 0])
    # composition order: a after b
    qx, _ = QUARTER_TURNS["x"]
    _, q_ab = g.pose_compose((np.zeros(3), q), (np.zeros(3), qx))
    assert np.allclose(g.quaternion_to_matrix(q_ab), QUARTER_TURNS["z"][1] @ QUARTER_TURNS["x"][1])


def test_7scenes_pose_is_taken_as_camera_to_world():
    m = np.eye(4)
    m[:3, :3] = QUARTER_TURNS["y"][1]
    m[:3, 3] = [0.5, -1.0, 2.0]
    t, q = g.pose_from_7scenes(m)
    assert np.allclose(t, [0.5, -1.0, 2.0])
    assert np.allclose(q, QUARTER_TURNS["y"][0])
    assert np.allclose(g.pose_to_matrix(t, q), m)


def test_cambridge_rotation_is_transposed_to_camera_to_world():
    # The file stores world-to-camera R_wc for a 90-degree turn about z; camera-to-world is R_wc^T.
    q_world_to_camera, r_wc = QUARTER_TURNS["z"]
    t, q = g.pose_from_cambridge([10.0, 20.0, 1.5], q_world_to_camera)
    assert np.allclose(t, [10.0, 20.0, 1.5])
    assert np.allclose(g.quaternion_to_matrix(q), r_wc.T)


def test_degenerate_quaternion_is_rejected():
    with pytest.raises(ValueError):
        g.canonical_quaternion([0, 0, 0, 0])


def test_the_planar_error_is_the_x_y_distance_and_the_rotation_about_the_world_up_axis():
    """A heading error of 0.3 rad about the world's z is all yaw, whatever the camera's tilt; a tilt error is
    none; the camera's own axes (its z looks forward) would give the wrong answer for a tilted camera."""
    tilted = g.quaternion_from_axis_angle([1.0, 0.0, 0.0], 1.2)
    turned = g.quaternion_multiply(g.quaternion_from_axis_angle([0.0, 0.0, 1.0], 0.3), tilted)
    truth = np.stack([tilted, g.quaternion_from_axis_angle([1.0, 0.0, 0.0], 1.0)])
    errors = g.planar_error(np.array([[1.0, 2.0, 5.0]] * 2), np.stack([turned, tilted]), np.zeros((2, 3)), truth)
    assert np.allclose(errors, [[np.sqrt(5.0), 0.3], [np.sqrt(5.0), 0.0]], atol=1e-9)
    in_camera_axes = g.quaternion_multiply(g.quaternion_conjugate(tilted), turned)  # R_gt^T R
    half_sine = np.linalg.norm(in_camera_axes[1:])
    assert abs(2.0 * np.arcsin(half_sine) * in_camera_axes[3] / half_sine) < 0.2  # misses most of the yaw
    yawed = g.quaternion_from_axis_angle([0.0, 0.0, 1.0], -3.0)
    assert g.planar_error(np.zeros(3), yawed, np.zeros(3), [1.0, 0.0, 0.0, 0.0])[1] == pytest.approx(3.0)


def test_rotation_vector_is_axis_times_angle_in_radians_for_either_sign():
    """30 deg about z is (0, 0, pi/6) from q and from -q; the identity is zero; 180 deg about x is (pi, 0, 0).
    (A vector of degrees, or of the quaternion's half angle, fails the first.)"""
    q = g.quaternion_from_axis_angle(np.array([0.0, 0.0, 1.0]), np.radians(30.0))
    assert np.allclose(g.rotation_vector(np.stack([q, -q])), [[0.0, 0.0, np.pi / 6]] * 2)
    assert np.allclose(g.rotation_vector(np.array([1.0, 0.0, 0.0, 0.0])), 0.0)
    assert np.allclose(g.rotation_vector(np.array([0.0, 1.0, 0.0, 0.0])), [np.pi, 0.0, 0.0])
    axis = np.array([0.0, 0.6, 0.8])
    assert np.allclose(g.rotation_vector(g.quaternion_from_axis_angle(axis, 2.5)[None]), [2.5 * axis])
