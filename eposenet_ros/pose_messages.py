"""The node's outgoing messages as a pure function of one frame's pose: no node, no graph, testable alone."""
from __future__ import annotations

from typing import Any, Sequence, Tuple

import numpy as np
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped


def pose_messages(stamp: Any, frame_id: str, position: Sequence[float], quaternion: Sequence[float],
                  covariance: np.ndarray) -> Tuple[PoseStamped, PoseWithCovarianceStamped]:
    """PoseStamped and PoseWithCovarianceStamped of a pose in ``frame_id`` at the camera frame's ``stamp``.

    ``quaternion`` is eposenet's (w, x, y, z); ROS fields are set by name. ``covariance`` is the 6x6 of
    (x, y, z, roll, pitch, yaw), sent row-major.
    """
    pose = PoseStamped()
    pose.header.stamp = stamp
    pose.header.frame_id = frame_id
    (pose.pose.position.x, pose.pose.position.y, pose.pose.position.z) = (float(v) for v in position)
    w, x, y, z = (float(v) for v in quaternion)
    o = pose.pose.orientation
    o.w, o.x, o.y, o.z = w, x, y, z
    with_cov = PoseWithCovarianceStamped()
    with_cov.header = pose.header
    with_cov.pose.pose = pose.pose
    with_cov.pose.covariance = [float(v) for v in np.asarray(covariance, dtype=np.float64).reshape(36)]
    return pose, with_cov
