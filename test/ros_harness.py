"""A real rclpy graph for tests: its own context and ROS_DOMAIN_ID, localhost-only discovery."""
import itertools
import os
import threading
import time
from typing import Callable, List

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CompressedImage, Image

from eposenet_core.data.image_codec import encode_image

# Each pytest-xdist worker draws from its own band of domains, so two workers' graphs never meet.
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:])
_BAND = 100 // int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
_DOMAINS = itertools.count()


def next_domain_id() -> int:
    """A ROS_DOMAIN_ID for one test (1..100 are safe on Linux), within this worker's band."""
    return 1 + _WORKER * _BAND + next(_DOMAINS) % _BAND


def isolate(domain_id: int) -> None:
    os.environ["ROS_DOMAIN_ID"] = str(domain_id)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


def wait_until(predicate: Callable[[], bool], timeout: float = 20.0, period: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period)
    return predicate()


def image_message(rgb: np.ndarray, stamp_ns: int, encoding: str = "rgb8", frame_id: str = "camera") -> Image:
    msg = Image()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    msg.header.frame_id = frame_id
    msg.height, msg.width = rgb.shape[:2]
    msg.encoding = encoding
    data = encode_image(rgb, encoding)
    msg.step = len(data) // msg.height
    msg.data = data
    return msg


def call(graph: "Graph", service_type, name: str, request, timeout: float = 20.0):
    """Call service ``name`` from the graph's test node and return its answer (asserting it came)."""
    client = graph.node.create_client(service_type, name)
    assert client.wait_for_service(timeout_sec=timeout), f"{name} is not offered"
    future = client.call_async(request)
    assert wait_until(future.done, timeout), f"{name} did not answer"
    graph.node.destroy_client(client)
    return future.result()


class Graph:
    """A context, an executor thread and a test node that publishes frames and records poses."""

    def __init__(self, image_topic: str = "image", pose_topic: str = "pose"):
        self.domain_id = next_domain_id()
        isolate(self.domain_id)
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.executor = MultiThreadedExecutor(num_threads=2, context=self.context)
        self.node = Node("eposenet_test_peer", context=self.context)
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self.image_pub = self.node.create_publisher(Image, image_topic, qos)
        self.compressed_pub = self.node.create_publisher(CompressedImage, image_topic + "/compressed", qos)
        self.poses: List[PoseStamped] = []
        self._lock = threading.Lock()
        self.node.create_subscription(PoseStamped, pose_topic, self._on_pose, qos)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:
            pass

    def _on_pose(self, msg: PoseStamped) -> None:
        with self._lock:
            self.poses.append(msg)

    def add(self, node: Node) -> Node:
        self.executor.add_node(node)
        return node

    def wait_for_subscriber(self, timeout: float = 20.0) -> None:
        assert wait_until(lambda: self.image_pub.get_subscription_count() > 0, timeout), "no subscriber matched"
        assert wait_until(lambda: self.node.count_publishers(self.node.resolve_topic_name("pose")) > 0, timeout)

    def send_and_wait(self, msg, compressed: bool = False, timeout: float = 20.0, resend: float = 2.0) -> PoseStamped:
        """Publish one frame and return the pose that answers it (matched by stamp).

        The frame is sent again every ``resend`` seconds until answered: right after
        discovery a best-effort subscription may miss the first sample.
        """
        publisher = self.compressed_pub if compressed else self.image_pub
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        found = []

        def answered():
            with self._lock:
                found[:] = [p for p in self.poses if (p.header.stamp.sec, p.header.stamp.nanosec) == stamp]
            return bool(found)

        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            publisher.publish(msg)
            if wait_until(answered, min(resend, max(deadline - time.monotonic(), 0.0))):
                return found[0]
        raise AssertionError(f"no pose for the frame stamped {stamp} within {timeout} s")

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
        self._thread.join(timeout=5.0)
