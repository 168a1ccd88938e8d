"""The node's messages, built without a node: quaternion fields by name, covariance row-major, stamp kept."""
import numpy as np
from builtin_interfaces.msg import Time

from eposenet_ros.pose_messages import pose_messages


def test_fields_are_set_by_name_and_the_covariance_goes_out_row_major():
    quaternion = np.array([0.5, 0.1, -0.3, 0.8]) / np.linalg.norm([0.5, 0.1, -0.3, 0.8])  # (w, x, y, z), no symmetry
    covariance = np.arange(36, dtype=float).reshape(6, 6)  # asymmetric: a transposed send would show
    stamp = Time(sec=12, nanosec=345)
    pose, with_cov = pose_messages(stamp, "map", [1.0, 2.0, 3.0], quaternion, covariance)
    o = pose.pose.orientation
    assert (o.w, o.x, o.y, o.z) == tuple(float(v) for v in quaternion)
    assert (pose.pose.position.x, pose.pose.position.y, pose.pose.position.z) == (1.0, 2.0, 3.0)
    assert pose.header.stamp == stamp and pose.header.frame_id == "map" and with_cov.header == pose.header
    assert list(with_cov.pose.covariance)[:7] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    assert with_cov.pose.pose == pose.pose
