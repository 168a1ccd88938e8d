"""Rotations, poses and the pose-error metric, in the project's conventions.

A pose is camera-to-world: ``t`` is the camera centre in the world frame and
``q`` rotates camera-frame vectors into the world frame. Quaternions are
(w, x, y, z), unit norm, with w >= 0 (docs/model.md, "Conventions"). Functions accept a
single value or a leading batch dimension.
"""
from __future__ import annotations

from typing import Tuple

import numpy as np

Pose = Tuple[np.ndarray, np.ndarray]


def canonical_quaternion(q: np.ndarray) -> np.ndarray:
    """Normalise ``q`` and flip it into the w >= 0 hemisphere (q and -q are the same rotation)."""
    q = np.asarray(q, dtype=np.float64)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norm == 0) or not np.all(np.isfinite(norm)):
        raise ValueError("quaternion must be finite and non-zero")
    q = q / norm
    return np.where(q[..., :1] < 0, -q, q)


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (..., 3, 3) of a (w, x, y, z) quaternion (..., 4)."""
    w, x, y, z = np.moveaxis(canonical_quaternion(q), -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def _matrix_to_quaternion_single(m: np.ndarray) -> np.ndarray:
    """Shepperd's method: pick the largest of 4w^2, 4x^2, 4y^2, 4z^2 for numerical stability."""
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    candidates = (trace, m[0, 0], m[1, 1], m[2, 2])
    k = int(np.argmax(candidates))
    if k == 0:
        s = 2.0 * np.sqrt(max(1.0 + trace, 0.0))
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif k == 1:
        s = 2.0 * np.sqrt(max(1.0 + m[0, 0] - m[1, 1] - m[2, 2], 0.0))
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif k == 2:
        s = 2.0 * np.sqrt(max(1.0 - m[0, 0] + m[1, 1] - m[2, 2], 0.0))
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(max(1.0 - m[0, 0] - m[1, 1] + m[2, 2], 0.0))
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    return np.asarray(q)


def matrix_to_quaternion(m: np.ndarray) -> np.ndarray:
    """Canonical (w, x, y, z) quaternion (..., 4) of rotation matrices (..., 3, 3)."""
    m = np.asarray(m, dtype=np.float64)
    if m.shape[-2:] != (3, 3):
        raise ValueError(f"expected (..., 3, 3) rotation matrices, got shape {m.shape}")
    flat = m.reshape(-1, 3, 3)
    q = np.stack([_matrix_to_quaternion_single(r) for r in flat])
    return canonical_quaternion(q.reshape(m.shape[:-2] + (4,)))


def quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b (apply b, then a), canonicalised."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=np.float64), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=np.float64), -1, 0)
    q = np.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)
    return canonical_quaternion(q)


def quaternion_conjugate(q: np.ndarray) -> np.ndarray:
    """Inverse rotation of a unit quaternion, canonicalised."""
    q = canonical_quaternion(q)
    return canonical_quaternion(q * np.array([1.0, -1.0, -1.0, -1.0]))


def quaternion_from_axis_angle(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Quaternion rotating by ``angle_rad`` about ``axis`` (right-handed)."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    half = 0.5 * angle_rad
    return canonical_quaternion(np.concatenate([[np.cos(half)], np.sin(half) * axis]))


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (..., 3) by quaternions ``q`` (..., 4)."""
    return np.einsum("...ij,...j->...i", quaternion_to_matrix(q), np.asarray(v, dtype=np.float64))


def pose_inverse(t: np.ndarray, q: np.ndarray) -> Pose:
    """Inverse of the rigid transform x -> R(q) x + t."""
    q_inv = quaternion_conjugate(q)
    return -rotate(q_inv, t), q_inv


def pose_compose(a: Pose, b: Pose) -> Pose:
    """Transform ``a`` after ``b``: x -> R_a (R_b x + t_b) + t_a."""
    t_a, q_a = a
    t_b, q_b = b
    return rotate(q_a, t_b) + np.asarray(t_a, dtype=np.float64), quaternion_multiply(q_a, q_b)


def position_error(t: np.ndarray, t_gt: np.ndarray) -> np.ndarray:
    """Euclidean distance between camera centres, in the units of the poses (metres)."""
    return np.linalg.norm(np.asarray(t, dtype=np.float64) - np.asarray(t_gt, dtype=np.float64), axis=-1)


def orientation_error_deg(q: np.ndarray, q_gt: np.ndarray) -> np.ndarray:
    """Rotation angle between two orientations in degrees: 2 acos(|<q, q_gt>|), clamped to [0, 1]."""
    dot = np.abs(np.sum(canonical_quaternion(q) * canonical_quaternion(q_gt), axis=-1))
    return np.degrees(2.0 * np.arccos(np.clip(dot, 0.0, 1.0)))


def planar_error(t: np.ndarray, q: np.ndarray, t_gt: np.ndarray, q_gt: np.ndarray) -> np.ndarray:
    """(..., 2): the x-y position error [m] and the yaw error [rad], the rotation error's component about the
    world's z axis (up, REP-103): what a planar consumer (AMCL, robot_localization's ``two_d_mode``) compares.
    The rotation error is the world-frame one, R(q) R(q_gt)^T, as a covariance's rotation block reads it."""
    xy = np.linalg.norm(np.asarray(t, np.float64)[..., :2] - np.asarray(t_gt, np.float64)[..., :2], axis=-1)
    error = quaternion_multiply(q, quaternion_conjugate(q_gt))
    half_sine = np.linalg.norm(error[..., 1:], axis=-1)
    # rotation vector = angle * axis; its z component is the yaw error
    scale = np.where(half_sine > 1e-12, 2.0 * np.arctan2(half_sine, error[..., 0]) / np.maximum(half_sine, 1e-12), 2.0)
    return np.stack([xy, np.abs(scale * error[..., 3])], axis=-1)


def pose_from_7scenes(matrix: np.ndarray) -> Pose:
    """Pose from a 7-Scenes ``frame-XXXXXX.pose.txt`` 4x4 matrix, which is already camera-to-world."""
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (4, 4):
        raise ValueError(f"7-Scenes pose must be 4x4, got {m.shape}")
    return m[:3, 3].copy(), matrix_to_quaternion(m[:3, :3])


def pose_from_cambridge(xyz: np.ndarray, wpqr: np.ndarray) -> Pose:
    """Pose from a Cambridge Landmarks row: XYZ is the camera centre, WPQR the world-to-camera rotation."""
    return np.asarray(xyz, dtype=np.float64).copy(), quaternion_conjugate(wpqr)


def pose_to_matrix(t: np.ndarray, q: np.ndarray) -> np.ndarray:
    """4x4 homogeneous matrix of a single pose."""
    m = np.eye(4)
    m[:3, :3] = quaternion_to_matrix(q)
    m[:3, 3] = t
    return m


def rotation_vector(q: np.ndarray) -> np.ndarray:
    """Axis times angle [rad] (in [0, pi]) of (w, x, y, z) quaternions [..., 4]: the rotation's tangent vector
    (a rotation just past pi is the one just short of it about the opposite axis)."""
    q = canonical_quaternion(np.asarray(q, dtype=np.float64))
    vector = q[..., 1:]
    norm = np.linalg.norm(vector, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(norm, q[..., :1])
    return np.where(norm > 1e-12, vector * angle / np.maximum(norm, 1e-12), 2.0 * vector)


def slerp(q0: np.ndarray, q1: np.ndarray, fraction: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation from ``q0`` (fraction 0) to ``q1`` (fraction 1), shortest arc."""
    q0 = canonical_quaternion(q0)
    q1 = canonical_quaternion(q1)
    f = np.asarray(fraction, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-9  # (almost) the same rotation: linear interpolation is exact enough
    safe = np.where(near, 1.0, sin_theta)
    w0 = np.where(near, 1.0 - f, np.sin((1.0 - f) * theta) / safe)
    w1 = np.where(near, f, np.sin(f * theta) / safe)
    return canonical_quaternion(w0 * q0 + w1 * q1)
