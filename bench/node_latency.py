"""Benchmark: end-to-end latency of the localizer node in its own process, against the bare model.

Publishes rgb8 frames at a fixed rate to the node over Fast DDS and measures,
per answered frame, receipt time minus the image stamp (set at publish time).
Runs once below capacity and once at twice capacity, next to the exported
model's own forward time at the same input size, all in one run.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
import torch
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image

from eposenet_core.model import EPoseNet, ModelConfig
from eposenet_core.model_io import load_inference_model, model_state, save_torchscript

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_md import command_line, machine, write_section  # noqa: E402


def make_model(path: Path, width: float, crop: int) -> Path:
    torch.manual_seed(0)
    config = ModelConfig(group_order=8, width=width)
    payload = {"model_config": config.to_dict(), "model": model_state(EPoseNet(config)),
               "preprocessing": {"image_size": crop + crop // 7, "crop_size": crop}}
    save_torchscript(payload, path)
    return path


def forward_ms(model_path: Path, runs: int = 40) -> float:
    model = load_inference_model(model_path)
    size = model.preprocessing.crop_size
    x = torch.rand(1, 3, size, size)
    for _ in range(5):
        model(x)
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        model(x)
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


class Client(Node):
    def __init__(self, context):
        super().__init__("latency_bench", context=context)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pub = self.create_publisher(Image, "/bench/image", qos)
        self.latencies = {}
        self.create_subscription(PoseStamped, "/pose", self.on_pose, QoSProfile(depth=100))

    def on_pose(self, msg):
        now = time.time_ns()
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.latencies[stamp] = (now - stamp) / 1e6


def run_rate(client: Client, frame: Image, rate_hz: float, seconds: float):
    client.latencies.clear()
    sent = 0
    start = time.monotonic()
    while time.monotonic() - start < seconds:
        due = start + sent / rate_hz
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        stamp = time.time_ns()
        frame.header.stamp.sec, frame.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        client.pub.publish(frame)
        sent += 1
    time.sleep(1.0)
    lat = np.array(list(client.latencies.values()))
    return {"rate": rate_hz, "sent": sent, "received": len(lat), "dropped": sent - len(lat),
            "processed_hz": len(lat) / seconds, "p50": float(np.percentile(lat, 50)),
            "p95": float(np.percentile(lat, 95)), "max": float(lat.max())}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", type=Path, help="exported model (default: an untrained full-width N=8 at 224 px)")
    parser.add_argument("--width", type=float, default=1.0)
    parser.add_argument("--crop", type=int, default=224)
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--frame-size", type=int, nargs=2, default=[320, 240], metavar=("W", "H"))
    parser.add_argument("--node-threads", type=int, default=0, help="the node's num_threads (0: torch's default)")
    args = parser.parse_args()
    start_all = time.perf_counter()
    tmp = Path(tempfile.mkdtemp())
    model = args.model or make_model(tmp / "model.pt", args.width, args.crop)
    bare = forward_ms(model)
    capacity = 1000.0 / bare
    domain = 90
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    node = subprocess.Popen([str(Path(sys.executable).with_name("localizer")), "--ros-args", "-p",
                             f"model_path:={model}", "-p", f"num_threads:={args.node_threads}",
                             "-r", "image:=/bench/image"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    client = Client(context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(client)
    threading.Thread(target=executor.spin, daemon=True).start()
    w, h = args.frame_size
    frame = Image(height=h, width=w, encoding="rgb8", step=3 * w)
    frame.data = np.random.default_rng(0).integers(0, 256, size=h * w * 3, dtype=np.uint8).tobytes()
    try:
        while client.pub.get_subscription_count() == 0 or client.count_publishers("/pose") == 0:
            time.sleep(0.1)
        run_rate(client, frame, capacity * 0.3, 3.0)  # warm-up
        below = run_rate(client, frame, capacity * 0.5, args.seconds)
        above = run_rate(client, frame, capacity * 2.0, args.seconds)
    finally:
        node.send_signal(signal.SIGINT)
        node.wait(timeout=20)
        executor.shutdown()
        rclpy.shutdown(context=context)
    rows = [("0.5x capacity", below), ("2x capacity", above)]
    table = ["| input | rate Hz | sent | localized | dropped | processed Hz | p50 ms | p95 ms | max ms |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, r in rows:
        table.append(f"| {name} | {r['rate']:.1f} | {r['sent']} | {r['received']} | {r['dropped']} | "
                     f"{r['processed_hz']:.1f} | {r['p50']:.1f} | {r['p95']:.1f} | {r['max']:.1f} |")
    p50_ratio = below["p50"] / bare
    p95_ratio = above["p95"] / below["p95"]
    verdicts = [
        f"- bare exported forward at {args.crop} px (batch 1, median of 40): {bare:.1f} ms, capacity {capacity:.1f} Hz",
        f"- p50 end-to-end latency below capacity / bare forward = {p50_ratio:.2f} (target <= 1.3): "
        f"{'met' if p50_ratio <= 1.3 else 'not met'}",
        f"- p95 at 2x capacity / p95 below capacity = {p95_ratio:.2f} (target <= 2, no queueing): "
        f"{'met' if p95_ratio <= 2 else 'not met'}",
    ]
    body = "\n".join(["## Localizer latency (`bench/node_latency.py`)", "", f"Machine: {machine()}  ",
                      f"Command: `{command_line()}`  ",
                      f"Model: {'untrained ' if args.model is None else ''}N=8 width {args.width} at {args.crop} px, "
                      f"frames {w}x{h} rgb8, {args.seconds:.0f} s per rate, node torch threads "
                      f"{args.node_threads or torch.get_num_threads()}; node and publisher share the CPU; "
                      f"wall time {time.perf_counter() - start_all:.0f} s.", "", *table, "", *verdicts])
    print("\n".join(table))
    print("\n".join(verdicts))
    write_section("node_latency", body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
