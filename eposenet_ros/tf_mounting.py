"""The camera's mounting from TF: the base_frame -> camera frame transform, when tf2_ros is installed.

tf2_ros comes with a system ROS 2 install (apt), not with the PyPI wheels, so it
is imported only when the ``mounting_from_tf`` parameter asks for it.
"""
from __future__ import annotations

from typing import Any, Dict

from eposenet_core.runtime.mounting import Mounting

from .localizer_parameters import StartupError
from .pose_estimator import RejectedFrame


def mounting_from_transform(transform: Any) -> Mounting:
    """A geometry_msgs/Transform of the camera in the base frame as a Mounting."""
    t, r = transform.translation, transform.rotation
    return Mounting.from_transform((t.x, t.y, t.z), (r.x, r.y, r.z, r.w))


class TfMounting:
    """Looks the mounting up in TF once per camera frame name (a mounting is static) and keeps it."""

    def __init__(self, node: Any, base_frame: str):
        try:
            import tf2_ros
        except ImportError as exc:
            raise StartupError("mounting_from_tf needs tf2_ros, which a system ROS 2 install provides "
                               "(apt install ros-jazzy-tf2-ros); give camera_mounting instead") from exc
        self._tf2 = tf2_ros
        self.buffer = tf2_ros.Buffer()
        self.listener = tf2_ros.TransformListener(self.buffer, node)
        self.base_frame = base_frame
        self._known: Dict[str, Mounting] = {}

    def mounting_for(self, camera_frame: str) -> Mounting:
        """The camera's pose in the base frame; RejectedFrame while TF does not know it yet."""
        if camera_frame not in self._known:
            from rclpy.time import Time

            try:
                stamped = self.buffer.lookup_transform(self.base_frame, camera_frame, Time())
            except self._tf2.TransformException as exc:  # unknown, unconnected, too old, or an empty frame name
                raise RejectedFrame("no_mounting_tf", f"no transform {self.base_frame} -> '{camera_frame}' in "
                                    f"TF yet: {exc}") from exc
            self._known[camera_frame] = mounting_from_transform(stamped.transform)
        return self._known[camera_frame]

    def close(self) -> None:
        """Stop listening to /tf and /tf_static (a managed node may configure again)."""
        self.listener.unregister()
