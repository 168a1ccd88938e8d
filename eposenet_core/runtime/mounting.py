"""The camera's mounting on the robot: between the camera pose the model regresses and the base pose.

The node turns camera poses into base poses with it, and training from ground
truth of the base (or a mocap body) turns those into camera poses, so a model
always learns the camera pose.

The model always estimates the camera (optical frame, OpenCV axes). With the
camera's pose in the base frame, ``T_base_camera``, the base pose in the map
is ``T_map_base = T_map_camera @ inverse(T_base_camera)``. The covariance
follows to first order: a rotation error ``dtheta`` of the camera (about the
map axes, the convention of PoseWithCovariance) moves the base by
``dtheta x (R_map_camera t_camera_base)``, so ``J = [[I, -[r]x], [0, I]]`` with
``r = R_map_camera t_camera_base`` and ``Sigma_base = J Sigma_camera J^T``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional, Sequence, Tuple

import numpy as np

from .. import geometry

UNIT_TOLERANCE = 1e-3


def skew(v: np.ndarray) -> np.ndarray:
    """The matrix [v]x with [v]x w = v x w."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


@dataclass(frozen=True)
class Mounting:
    """The camera's pose in the base frame: position (m) and (w, x, y, z) quaternion."""

    position: np.ndarray
    quaternion: np.ndarray

    @classmethod
    def from_parameter(cls, values: Optional[Sequence[Any]]) -> Optional["Mounting"]:
        """``[x, y, z, qx, qy, qz, qw]`` (static_transform_publisher's order), or None for ``[]`` (which a
        parameters file's empty list arrives as: unset)."""
        values = list(values or [])
        if not values:
            return None
        if len(values) != 7 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            raise ValueError(f"camera_mounting must be 7 numbers [x, y, z, qx, qy, qz, qw], not {values}")
        x, y, z, qx, qy, qz, qw = (float(v) for v in values)
        q = np.array([qw, qx, qy, qz])
        if not np.all(np.isfinite(q)) or abs(np.linalg.norm(q) - 1.0) > UNIT_TOLERANCE:
            raise ValueError(f"camera_mounting quaternion (qx, qy, qz, qw) must be unit, not {(qx, qy, qz, qw)}")
        return cls(np.array([x, y, z]), geometry.canonical_quaternion(q))

    @classmethod
    def from_transform(cls, translation: Sequence[float], rotation_xyzw: Sequence[float]) -> "Mounting":
        """From a base -> camera transform as TF gives it (translation, rotation as x, y, z, w)."""
        return cls.from_parameter([*translation, *rotation_xyzw])

    def base_pose(self, position: np.ndarray, quaternion: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Base pose in the map from the camera pose in the map."""
        return geometry.pose_compose((position, quaternion), geometry.pose_inverse(self.position, self.quaternion))

    def camera_poses(self, positions: np.ndarray, quaternions: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Camera poses [N, 3], [N, 4] in the map from base poses: T_map_camera = T_map_base @ T_base_camera."""
        mount = (self.position, self.quaternion)
        pairs = [geometry.pose_compose((p, q), mount) for p, q in zip(positions, quaternions)]
        if not pairs:
            return np.zeros((0, 3)), np.zeros((0, 4))
        return np.stack([p for p, _ in pairs]), np.stack([geometry.canonical_quaternion(q) for _, q in pairs])

    def base_covariance(self, covariance: np.ndarray, camera_quaternion: np.ndarray) -> np.ndarray:
        """6x6 (x, y, z, rotation about x, y, z) covariance of the base pose from the camera pose's."""
        camera_to_base, _ = geometry.pose_inverse(self.position, self.quaternion)
        lever = geometry.rotate(camera_quaternion, camera_to_base)
        jacobian = np.eye(6)
        jacobian[:3, 3:] = -skew(lever)
        return jacobian @ np.asarray(covariance, dtype=np.float64).reshape(6, 6) @ jacobian.T
