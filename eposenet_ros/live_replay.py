"""Publish a bag's frames over DDS to a localizer, paced by their log times, and record its poses."""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Set, Tuple

import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CompressedImage, Image

from eposenet_core.data.bags import BagMessage

from .replay_errors import ReplayError

MATCH_TIMEOUT_S = 60.0
SETTLE_S = 2.0


def _stamp_key(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class _Recorder(Node):
    def __init__(self, context: Context, image_topic: str, compressed: bool, pose_topic: str):
        super().__init__("eposenet_replay", context=context)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.image_type = CompressedImage if compressed else Image
        self.publisher = self.create_publisher(self.image_type, image_topic, qos)
        self.poses: Dict[int, Tuple[PoseStamped, int]] = {}
        self.lock = threading.Lock()
        self.create_subscription(PoseStamped, pose_topic, self._on_pose, QoSProfile(depth=100,
                                 reliability=ReliabilityPolicy.RELIABLE))
        self.pose_topic = pose_topic

    def _on_pose(self, msg: PoseStamped) -> None:
        with self.lock:
            self.poses[_stamp_key(msg.header.stamp)] = (msg, time.time_ns())


def start_localizer(model: Path, image_topic: str, compressed: bool, pose_topic: str,
                    domain_id: int, allow_torchscript: bool = False) -> subprocess.Popen:
    """The localizer console script in its own process, remapped onto the bag's topics."""
    image_remap = image_topic[: -len("/compressed")] if compressed else image_topic
    executable = Path(sys.executable).with_name("localizer")
    cmd = [str(executable) if executable.exists() else "localizer", "--ros-args", "-p", f"model_path:={model}",
           "-p", f"allow_torchscript:={str(allow_torchscript).lower()}",
           "-r", f"image:={image_remap}", "-r", f"pose:={pose_topic}"]
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def replay_live(frames: Sequence[BagMessage], image_topic: str, compressed: bool, pose_topic: str,
                rate: float, model: Optional[Path] = None, log=print,
                allow_torchscript: bool = False) -> Tuple[List[Tuple[PoseStamped, int]], Set[int]]:
    """Publish ``frames`` (raw CDR) paced by log time / ``rate``.

    Returns (pose, receipt ns) of every pose received and the stamps of the frames sent.
    """
    domain_id = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    node_proc = start_localizer(model, image_topic, compressed, pose_topic, domain_id,
                                allow_torchscript) if model else None
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    executor = SingleThreadedExecutor(context=context)
    recorder = _Recorder(context, image_topic, compressed, pose_topic)
    executor.add_node(recorder)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        deadline = time.monotonic() + MATCH_TIMEOUT_S
        while recorder.publisher.get_subscription_count() == 0 or recorder.count_publishers(pose_topic) == 0:
            if node_proc is not None and node_proc.poll() is not None:
                raise ReplayError(f"the localizer exited with code {node_proc.returncode}: "
                                  f"{node_proc.stderr.read().strip()[-500:]}")
            if time.monotonic() > deadline:
                raise ReplayError(f"no localizer subscribed to {image_topic} and published {pose_topic} "
                                  f"within {MATCH_TIMEOUT_S:.0f} s (start one, or pass --model)")
            time.sleep(0.05)
        time.sleep(0.5)  # let both directions of discovery settle before the first frame
        log(f"localizer found; sending {len(frames)} frames at {rate:g}x")
        sent: Set[int] = set()
        t0_log = frames[0].log_time_ns if frames else 0
        t0 = time.monotonic()
        for i, frame in enumerate(frames):
            due = t0 + (frame.log_time_ns - t0_log) / 1e9 / rate
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            message = deserialize_message(frame.message, recorder.image_type)
            sent.add(_stamp_key(message.header.stamp))
            recorder.publisher.publish(message)
            if (i + 1) % 50 == 0:
                log(f"sent {i + 1}/{len(frames)} frames, {len(recorder.poses)} poses back")
        settle_until = time.monotonic() + SETTLE_S
        last_count = -1
        while time.monotonic() < settle_until or len(recorder.poses) != last_count:
            last_count = len(recorder.poses)
            time.sleep(0.25)
            if time.monotonic() > settle_until + 10:
                break
        with recorder.lock:
            return list(recorder.poses.values()), sent
    finally:
        executor.shutdown(timeout_sec=2.0)
        recorder.destroy_node()
        rclpy.shutdown(context=context)
        if node_proc is not None:
            node_proc.send_signal(2)
            try:
                node_proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                node_proc.kill()
