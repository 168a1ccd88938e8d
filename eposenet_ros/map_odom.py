"""map -> odom per REP-105, from the localized base pose and odometry's odom -> base (no ROS imports).

A robot without AMCL needs the camera localizer itself to hold the map frame: map -> odom is the
correction that makes map -> odom -> base equal the localized base pose at the image's stamp. Only
frames that pass the confidence gate update it; between fixes the last one is held (and re-stamped by
the node). With ``smoothing`` s in [0, 1) each fix moves the held transform (1 - s) of the way to the
new one (linear in position, slerp in orientation), so one noisy fix does not jerk the robot's map
pose; 0 takes every fix as it is (docs/node.md, "map -> odom").
"""
from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

from eposenet_core import geometry
from eposenet_core.data.tf_tree import TfError, TfTree

Pose = Tuple[np.ndarray, np.ndarray]  # position [3], (w, x, y, z) quaternion [4]


def map_to_odom(map_base: Pose, odom_base: Pose) -> Pose:
    """T_map_odom = T_map_base @ inv(T_odom_base)."""
    return geometry.pose_compose(map_base, geometry.pose_inverse(*odom_base))


class MapOdom:
    """The map -> odom transform the node holds, updated by each confident fix."""

    def __init__(self, odom_frame: str, base_frame: str, smoothing: float = 0.0, max_gap_s: float = 0.1):
        if not 0.0 <= smoothing < 1.0:
            raise ValueError(f"smoothing must be within [0, 1), not {smoothing}")
        self.odom_frame, self.base_frame = odom_frame, base_frame
        self.smoothing = float(smoothing)
        self.max_gap_ns = int(max_gap_s * 1e9)
        self.tree = TfTree()
        self.current: Optional[Pose] = None

    def odom_base_at(self, stamp_ns: int) -> Pose:
        """odom -> base at ``stamp_ns`` from the TF received so far; a TfError says why there is none."""
        match = self.tree.poses(self.odom_frame, self.base_frame, [stamp_ns], self.max_gap_ns)
        if not match.matched[0]:
            raise TfError(f"no {self.odom_frame} -> {self.base_frame} transform within "
                          f"{self.max_gap_ns / 1e9:g} s of the image stamp")
        return match.positions[0], match.quaternions[0]

    def update(self, stamp_ns: int, map_base: Pose) -> Pose:
        """Take a confident fix (the base pose in the map at ``stamp_ns``); the transform now held."""
        fix = map_to_odom(map_base, self.odom_base_at(stamp_ns))
        if self.current is None or self.smoothing == 0.0:
            self.current = fix
        else:
            keep = self.smoothing
            position = keep * self.current[0] + (1 - keep) * fix[0]
            quaternion = geometry.slerp(self.current[1][None], fix[1][None], np.array([1 - keep]))[0]
            self.current = (position, quaternion)
        return self.current
