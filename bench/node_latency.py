"""Benchmark: end-to-end latency of the localizer node in its own process, against the bare model.

The same untrained N=8 model (the trainer's default kernels) is exported to ONNX, to ONNX with a retrieval
database (the refined pose, ``--refine-frames`` training frames of random
descriptors and poses: the lookup's cost does not depend on what they hold)
and to TorchScript. For each
runtime the node starts in its own process (time to its first pose is
measured), rgb8 frames are published at a fixed rate over Fast DDS, and per
answered frame the receipt time minus the image stamp (set at publish time)
is taken, below and at twice capacity, idle and beside a CPU-bound neighbour
process. The bare answer time of the same file in the same runtime (its network
and lookup, without decoding or the node), with the node's thread count, is
measured in the same run; the geometric path is set against the network alone. The publisher is this
process and shares the CPU with the node.

With ``--geometric`` (default) the network of the trainer's default size runs on
640x480 frames of the room world, alone and with a localization map beside it
(bench/geometric_model.py), through the node and stage by stage in this process.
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
from typing import List, Optional

import numpy as np
import rclpy
import torch
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image

from eposenet_core.models.epose_net import EPoseNet, ModelConfig
from eposenet_core.runtime.model_files import model_state, save_onnx, save_torchscript
from eposenet_core.runtime.loader import load_pose_model
from eposenet_core.runtime.retrieval import Fusion, RetrievalDatabase
from eposenet_core.runtime.vocabulary import DESCRIPTOR_OUTPUT
from eposenet_core.training.trainer import default_kernels

sys.path.insert(0, str(Path(__file__).resolve().parent))
from geometric_model import STAGES, default_size_payload, export_with_map, render_world, stage_times  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402
from runtimes import cpu_neighbour  # noqa: E402

RUNTIMES = {"onnxruntime": ("model.onnx", save_onnx), "TorchScript": ("model.pt", save_torchscript)}
REFINED = "onnxruntime, retrieval-refined"
GEOMETRIC_PLAIN, GEOMETRIC = "onnxruntime, default size", "onnxruntime, default size, geometric (map)"
FUSION = Fusion(neighbours=4, position_weight=0.5, orientation_weight=0.5)  # the most neighbours export fits often
# the rolled queries' rule export fits for an equivariant head: both rules' poses are computed for every frame
ROLLED_FUSION = Fusion(neighbours=8, position_weight=0.6, orientation_weight=0.8, temperature=0.02)


def make_models(folder: Path, width: float, crop: int, refine_frames: int) -> dict:
    """The same untrained N=8 model as an ONNX file, an ONNX file with a retrieval database of
    ``refine_frames`` frames, and a TorchScript file."""
    torch.manual_seed(0)
    config = ModelConfig(group_order=8, width=width, kernels=default_kernels(8))
    payload = {"model_config": config.to_dict(), "model": model_state(EPoseNet(config)),
               "preprocessing": {"image_size": crop + crop // 7, "crop_size": crop}}
    paths = {}
    for runtime, (name, save) in RUNTIMES.items():
        save(payload, folder / name)
        paths[runtime] = folder / name
    probe = np.zeros((1, 3, crop, crop), np.float32)
    dims = load_pose_model(paths["onnxruntime"]).run(probe)[DESCRIPTOR_OUTPUT].shape[1]
    rng = np.random.default_rng(0)
    quaternions = rng.normal(size=(refine_frames, 4))
    database = RetrievalDatabase.build(rng.normal(size=(refine_frames, dims)),
                                       rng.uniform(-np.pi, np.pi, refine_frames), rng.normal(size=(refine_frames, 3)),
                                       quaternions / np.linalg.norm(quaternions, axis=1, keepdims=True))
    database.fusion, database.rolled_fusion = FUSION, ROLLED_FUSION
    paths[REFINED] = folder / "refined.onnx"
    save_onnx(payload, paths[REFINED], database)
    return paths


def forward_ms(model_path: Path, threads: int, runs: int = 40) -> float:
    """Median batch-1 answer time of the file in its runtime (the network and, with retrieval data, the
    lookup; preprocessing excepted), with ``threads`` CPU threads."""
    model = load_pose_model(model_path, allow_torchscript=True, num_threads=threads)
    rgb = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    x, views = model.preprocessing.for_inference_with_view(rgb)
    for _ in range(5):
        model.predict(x, views)
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        model.predict(x, views)
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def package_mb(name: str) -> float:
    """Installed size of a package folder in this environment."""
    module = __import__(name)
    folder = Path(module.__file__).parent
    return sum(f.stat().st_size for f in folder.rglob("*") if f.is_file()) / 1e6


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


def image_message(rgb: np.ndarray) -> Image:
    """An rgb8 Image of an RGB uint8 array (its stamp is set when it is published)."""
    h, w = rgb.shape[:2]
    return Image(height=h, width=w, encoding="rgb8", step=3 * w, data=np.ascontiguousarray(rgb).tobytes())


def run_rate(client: Client, frames: List[Image], rate_hz: float, seconds: float):
    """Publish ``frames`` in turn at ``rate_hz`` for ``seconds``; latency percentiles of the poses received."""
    client.latencies.clear()
    sent = 0
    start = time.monotonic()
    while time.monotonic() - start < seconds:
        due = start + sent / rate_hz
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        frame = frames[sent % len(frames)]
        stamp = time.time_ns()
        frame.header.stamp.sec, frame.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        client.pub.publish(frame)
        sent += 1
    time.sleep(1.0)
    lat = np.array(list(client.latencies.values()))
    return {"rate": rate_hz, "sent": sent, "received": len(lat), "dropped": sent - len(lat),
            "processed_hz": len(lat) / seconds, "p50": float(np.percentile(lat, 50)),
            "p95": float(np.percentile(lat, 95)), "max": float(lat.max())}


def measure(model: Path, threads: int, frames: List[Image], seconds: float, domain: int,
            frame_ms: Optional[float] = None) -> dict:
    """Start the node on ``model``; time to its first pose; latency below and at twice its capacity (one
    frame per ``frame_ms``, by default per bare forward)."""
    bare = forward_ms(model, threads)
    capacity = 1000.0 / (frame_ms or bare)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    started = time.monotonic()
    node = subprocess.Popen([str(Path(sys.executable).with_name("localizer")), "--ros-args", "-p",
                             f"model_path:={model}", "-p", f"num_threads:={threads}", "-p", "allow_torchscript:=true",
                             "-r", "image:=/bench/image"], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    client = Client(context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(client)
    threading.Thread(target=executor.spin, daemon=True).start()
    try:
        first_pose_s = None
        while first_pose_s is None:
            frame = frames[0]
            stamp = time.time_ns()
            frame.header.stamp.sec, frame.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            client.pub.publish(frame)
            time.sleep(0.05)
            if client.latencies:
                first_pose_s = time.monotonic() - started
        run_rate(client, frames, capacity * 0.3, 3.0)  # warm-up
        below = run_rate(client, frames, capacity * 0.5, seconds)
        above = run_rate(client, frames, capacity * 2.0, seconds)
    finally:
        node.send_signal(signal.SIGINT)
        node.wait(timeout=20)
        executor.shutdown()
        rclpy.shutdown(context=context)
    return {"bare_ms": bare, "capacity_hz": capacity, "first_pose_s": first_pose_s, "below": below, "above": above}


def geometric_runs(folder: Path, threads: int, seconds: float, domain: int) -> tuple:
    """The default-size network on 640x480 frames of the room world through the node, alone and with its
    localization map, idle; with the stage times of the geometric path measured in this process."""
    world = render_world(640)
    payload = default_size_payload()
    plain = folder / "default_size.onnx"
    save_onnx(payload, plain)
    geometric = export_with_map(payload, world["mapping"], folder)
    rgbs = [world["test"].load_image(i) for i in range(len(world["test"]))]
    stages = stage_times(geometric, rgbs, threads)
    frames = [image_message(rgb) for rgb in rgbs]
    results = {}
    for runtime, model, frame_ms in ((GEOMETRIC_PLAIN, plain, None), (GEOMETRIC, geometric, stages["estimator"])):
        results[("idle, 640x480 room frames", runtime)] = measure(model, threads, frames, seconds, domain, frame_ms)
        print(runtime, results[("idle, 640x480 room frames", runtime)], flush=True)
    return results, stages, len(frames)


def geometric_verdicts(results: dict, stages: dict, frames: int) -> List[str]:
    """The geometric path's node p50 against the forward alone, and where its time goes."""
    (_, plain), (_, geometric) = sorted(results.items(), key=lambda item: item[0][1] == GEOMETRIC)
    ratio = geometric["below"]["p50"] / plain["bare_ms"]  # the plain file's answer is the forward alone
    total = sum(stages[name] for name in STAGES)
    shares = ", ".join(f"{name} {stages[name]:.1f} ms ({100 * stages[name] / total:.0f}%)" for name in STAGES)
    return [f"- 640x480, default-size network with its map: node p50 / the network's bare forward = {ratio:.2f} "
            f"(target <= 2: {'met' if ratio <= 2 else 'NOT met'}); over the same network's node p50 without the map "
            f"{geometric['below']['p50'] / plain['below']['p50']:.2f}",
            f"- its stages one after another in this process (median of {frames} frames of the test route, "
            f"decoding excepted): {shares}; the estimator, which detects the features while the network runs, "
            f"{stages['estimator']:.1f} ms against {stages['sequential']:.1f} ms in sequence; "
            f"{100 * stages['accepted']:.0f}% of the frames published the geometric pose (the untrained "
            "network's retrieval and prior; bench/geometric.py measures a trained one's)"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--width", type=float, default=1.0)
    parser.add_argument("--crop", type=int, default=225)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--frame-size", type=int, nargs=2, default=[320, 240], metavar=("W", "H"))
    parser.add_argument("--node-threads", type=int, default=1,
                        help="the node's num_threads, also used for the bare forward times")
    parser.add_argument("--refine-frames", type=int, default=1000,
                        help="training frames in the refined model's retrieval database")
    parser.add_argument("--geometric", action=argparse.BooleanOptionalAction, default=True,
                        help="also the default-size network with a localization map on 640x480 world frames")
    args = parser.parse_args()
    start_all = time.perf_counter()
    folder = Path(tempfile.mkdtemp())
    models = make_models(folder, args.width, args.crop, args.refine_frames)
    w, h = args.frame_size
    frame = Image(height=h, width=w, encoding="rgb8", step=3 * w)
    frame.data = np.random.default_rng(0).integers(0, 256, size=h * w * 3, dtype=np.uint8).tobytes()
    results = {}
    for domain, (condition, neighbours) in enumerate((("idle", 0), ("beside a CPU-bound neighbour", 1)), 90):
        for runtime, model in models.items():
            with cpu_neighbour(neighbours):
                results[(condition, runtime)] = measure(model, args.node_threads, [frame], args.seconds, domain)
            print(condition, runtime, results[(condition, runtime)], flush=True)
    geometric_lines = []
    if args.geometric:
        found, stages, count = geometric_runs(folder, args.node_threads, args.seconds, 92)
        results.update(found)
        geometric_lines = geometric_verdicts(found, stages, count)
    table = ["| condition | runtime | bare forward ms | first pose after start s | input Hz | localized / sent | "
             "p50 ms | p95 ms | p50 / forward | p95 at 2x / p95 |", "|---|---|---|---|---|---|---|---|---|---|"]
    verdicts = []
    for (condition, runtime), r in results.items():
        below, above = r["below"], r["above"]
        p50_ratio, p95_ratio = below["p50"] / r["bare_ms"], above["p95"] / below["p95"]
        table.append(f"| {condition} | {runtime} | {r['bare_ms']:.1f} | {r['first_pose_s']:.1f} | "
                     f"{below['rate']:.1f} | {below['received']}/{below['sent']} | {below['p50']:.1f} | "
                     f"{below['p95']:.1f} | {p50_ratio:.2f} | {p95_ratio:.2f} |")
        verdicts.append(f"- {condition}, {runtime}: node p50 / bare forward of the same runtime = {p50_ratio:.2f} "
                        f"(target <= 1.3: {'met' if p50_ratio <= 1.3 else 'NOT met'}); at 2x capacity "
                        f"{above['received']}/{above['sent']} localized, p95 ratio {p95_ratio:.2f} (target <= 2: "
                        f"{'met' if p95_ratio <= 2 else 'NOT met'})")
    for condition in dict.fromkeys(condition for condition, _ in results):
        if (condition, REFINED) in results and (condition, "onnxruntime") in results:
            ratio = results[(condition, REFINED)]["below"]["p50"] / results[(condition, "onnxruntime")]["below"]["p50"]
            verdicts.append(f"- {condition}: node p50 with refinement ({args.refine_frames} frames) / without, "
                            f"both onnxruntime = {ratio:.2f} (target <= 1.1: {'met' if ratio <= 1.1 else 'NOT met'})")
    verdicts.extend(geometric_lines)
    sizes = {name: package_mb(name) for name in ("onnxruntime", "torch")}
    verdicts.append(f"- installed size of the runtime beside numpy/OpenCV/rclpy: onnxruntime "
                    f"{sizes['onnxruntime']:.0f} MB, torch {sizes['torch']:.0f} MB (CPU build; a CUDA build adds "
                    "several GB)")
    body = "\n".join(["## Localizer latency (`bench/node_latency.py`)", "", f"Machine: {machine()}  ",
                      f"Command: `{command_line()}`  ",
                      f"Model: untrained N=8 (e2wrn 5x5 kernels, the trainer's default) width {args.width} at "
                      f"{args.crop} px, the same weights in every file; "
                      f"frames {w}x{h} rgb8 (the geometric rows: the room world's test route at 640x480), "
                      f"{args.seconds:.0f} s per rate at 0.5x and 2x capacity; node threads "
                      f"{args.node_threads} (bare forward measured with the same); the publisher is the benchmark "
                      f"process and shares the 2 cores with the node (and the neighbour, when there is one); wall "
                      f"time {time.perf_counter() - start_all:.0f} s.", "", *table, "", *verdicts])
    print(body)
    write_section("node_latency", body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
