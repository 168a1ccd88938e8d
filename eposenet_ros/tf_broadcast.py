"""The node's map -> odom broadcast over /tf: a listener of /tf and /tf_static that keeps odometry's
transforms, and a publisher that sends the held map -> odom at each fix and, re-stamped, at a rate.

tf2_ros comes with a system ROS 2 install, not with the PyPI wheels, so this reads and writes
tf2_msgs/TFMessage itself (tools/build_tf2_msgs.sh builds the type where no install provides it).
"""
from __future__ import annotations

import threading
from typing import Any, Callable, Optional

import numpy as np
from geometry_msgs.msg import TransformStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from eposenet_core.data.tf_tree import TfError

from .localizer_parameters import StartupError
from .map_odom import MapOdom

TF_BUFFER_S = 10.0  # odometry kept for lookups, as tf2's default cache time


def tf_message_type() -> Any:
    try:
        from tf2_msgs.msg import TFMessage
    except ImportError as exc:
        raise StartupError("publish_tf needs tf2_msgs (a system ROS 2 install, or tools/build_tf2_msgs.sh in "
                           "a virtual environment)") from exc
    return TFMessage


class TfBroadcast:
    """Listens to /tf and /tf_static, publishes map -> odom on /tf; :meth:`fix` updates it from a fix."""

    def __init__(self, node: Any, map_frame: str, map_odom: MapOdom, tolerance_s: float, rate_hz: float,
                 make_publisher: Callable, destroy_publisher: Callable, active: Callable[[], bool]):
        """``active`` says whether to publish now (a managed node that is not active publishes nothing)."""
        tf_message = tf_message_type()
        self.node, self.map_frame, self.map_odom = node, map_frame, map_odom
        self.active = active
        self._lock = threading.Lock()  # the tree is filled by the executor and read by the inference worker
        self.tolerance_ns = int(tolerance_s * 1e9)
        self._message = tf_message
        self._closers = []
        self.last_stamp_ns: Optional[int] = None
        try:  # what is opened is recorded as it is opened, so a failure closes it
            self.publisher = make_publisher(tf_message, "/tf", QoSProfile(depth=100,
                                                                          reliability=ReliabilityPolicy.RELIABLE))
            self._closers.append(lambda: destroy_publisher(self.publisher))
            latched = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
            for topic, qos, static in (("/tf", QoSProfile(depth=100), False), ("/tf_static", latched, True)):
                sub = node.create_subscription(tf_message, topic, lambda m, s=static: self._on_tf(m, s), qos)
                self._closers.append(lambda sub=sub: node.destroy_subscription(sub))
            timer = node.create_timer(1.0 / rate_hz, self.restamp)
            self._closers.append(lambda: node.destroy_timer(timer))
        except BaseException:
            self.close()
            raise

    def _on_tf(self, message: Any, static: bool) -> None:
        newest = None
        for t in message.transforms:
            if t.child_frame_id == self.map_odom.odom_frame and t.header.frame_id == self.map_frame:
                continue  # our own broadcast
            stamp = t.header.stamp.sec * 1_000_000_000 + t.header.stamp.nanosec
            tr, r = t.transform.translation, t.transform.rotation
            try:
                with self._lock:
                    self.map_odom.tree.add(t.header.frame_id, t.child_frame_id, stamp, (tr.x, tr.y, tr.z),
                                           (r.w, r.x, r.y, r.z), static=static)
            except TfError as exc:
                self.node.get_logger().warning(f"ignoring a transform on /tf: {exc}", throttle_duration_sec=5.0)
            newest = stamp if newest is None else max(newest, stamp)
        if newest is not None and not static:
            with self._lock:
                self.map_odom.tree.forget_before(newest - int(TF_BUFFER_S * 1e9))

    def fix(self, stamp_ns: int, base_position: np.ndarray, base_quaternion: np.ndarray) -> None:
        """Update map -> odom from a confident base pose at ``stamp_ns`` and publish it; a TfError when
        odometry has no transform at that stamp (the transform is then left as it was)."""
        with self._lock:
            self.map_odom.update(stamp_ns, (base_position, base_quaternion))
        self._publish(stamp_ns + self.tolerance_ns)
        # and at once stamped now: an image stamp lies behind the last re-stamp, and TF's newest entry
        # would carry the old transform until the next one
        self.restamp()

    def restamp(self) -> None:
        """Publish the held transform again, stamped now (plus the tolerance), so TF users never see it age."""
        if self.map_odom.current is not None and self.active():
            self._publish(self.node.get_clock().now().nanoseconds + self.tolerance_ns)

    def _publish(self, stamp_ns: int) -> None:
        position, quaternion = self.map_odom.current
        t = TransformStamped()
        t.header.stamp.sec, t.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        t.header.frame_id, t.child_frame_id = self.map_frame, self.map_odom.odom_frame
        t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = (float(v) for v in position)
        w, x, y, z = (float(v) for v in quaternion)
        t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z, t.transform.rotation.w = x, y, z, w
        self.last_stamp_ns = int(stamp_ns)
        self.publisher.publish(self._message(transforms=[t]))

    def close(self) -> None:
        closers, self._closers = self._closers, []
        for close in reversed(closers):
            close()
