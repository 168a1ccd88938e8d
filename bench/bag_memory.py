"""Benchmark: memory and data throughput of training from long bags.

Writes synthetic rosbag2 bags of 1k, 4k and 16k CompressedImage frames at
640x480 (a few dozen rendered views of the synthetic room, cycled, each with
its own ground-truth pose), trains one epoch from each in its own process and
reports that process's peak resident memory (its DataLoader workers
included). Then times the data pipeline alone (cached frames -> crops ->
batches through the DataLoader) against the images/s one training step
consumes. Targets: peak memory grows by less than 20% from 1k to 16k frames;
the pipeline delivers at least 3x what training consumes.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import fresh, save_json  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402

from eposenet_core import geometry  # noqa: E402
from eposenet_core.data.bags import BagWriter, header, pose_stamped  # noqa: E402
from eposenet_core.data.datasets import open_dataset  # noqa: E402
from eposenet_core.data.image_codec import encode_compressed  # noqa: E402
from eposenet_core.runtime.preprocessing import Preprocessing  # noqa: E402
from eposenet_core.data.training_frames import TrainingFrames  # noqa: E402
from eposenet_core.data.synthetic_scene import SyntheticScene, SyntheticSpec, split_poses  # noqa: E402

SIZES = (1000, 4000, 16000)
VIEWS = 48
SETTINGS = ["--image-size", "68", "--crop-size", "65", "--width", "0.25", "--mlp-dims", "64", "64",
            "--batch-size", "32", "--lr", "1e-3", "--epochs", "1", "--quiet"]


def write_bag(path: Path, frames: int, views) -> None:
    """``frames`` JPEG frames at 30 Hz cycling through ``views`` [(jpeg bytes, position, quaternion)]."""
    with BagWriter(path) as writer:
        for k in range(frames):
            jpeg, position, quaternion = views[k % len(views)]
            ns = k * 33_333_333
            writer.write("/camera/image_raw/compressed", "sensor_msgs/CompressedImage",
                         {"header": header(ns, "camera"), "format": "jpeg", "data": jpeg}, ns)
            writer.write("/ground_truth/pose", "geometry_msgs/PoseStamped",
                         pose_stamped(ns, "map", position, quaternion), ns)


def peak_rss_mb(cmd) -> tuple:
    """(peak resident memory in MB of the process and the descendants it waited for, wall seconds)."""
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    stderr = proc.stderr.read().decode()
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed: {stderr[-2000:]}")
    return usage.ru_maxrss / 1024.0, time.perf_counter() - start


def pipeline_rate(bag: Path, workers: int, batch: int = 32) -> float:
    """Images/s the DataLoader delivers from the frame cache of ``bag`` (one epoch, no model)."""
    dataset = open_dataset(bag)
    frames = TrainingFrames(dataset, Preprocessing(68, 65), random_crop=True)
    order = np.random.default_rng(0).permutation(len(frames))
    batches = [[(0, int(i)) for i in order[k:k + batch]] for k in range(0, len(order), batch)]
    loader = torch.utils.data.DataLoader(frames, batch_sampler=batches, num_workers=workers)
    start, seen = time.perf_counter(), 0
    for images, _, _ in loader:
        seen += len(images)
    return seen / (time.perf_counter() - start)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("bench/runs/bag_memory"))
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    start = time.perf_counter()
    out = fresh(args.out)
    spec = SyntheticSpec(width=640, height=480, train_frames=VIEWS)
    scene = SyntheticScene(spec.seed)
    positions, quats = split_poses(spec, "train")
    print(f"rendering {VIEWS} views at 640x480", flush=True)
    views = [(encode_compressed(scene.render(spec.intrinsics, p, geometry.quaternion_to_matrix(q)), "jpeg"), p, q)
             for p, q in zip(positions, quats)]
    rows, results = [], {}
    for n in SIZES:
        bag = out / f"bag_{n}"
        write_bag(bag, n, views)
        size_mb = sum(f.stat().st_size for f in bag.iterdir()) / 1e6
        run = out / f"run_{n}"
        peak, wall = peak_rss_mb([sys.executable, "-m", "eposenet_core.commands.train", str(bag), "--out", str(run),
                                  "--workers", str(args.workers), *SETTINGS])
        rate = json.loads((run / "log.json").read_text())[0]["images_per_s"]
        results[n] = {"peak_rss_mb": peak, "wall_s": wall, "bag_mb": size_mb, "train_images_per_s": rate}
        rows.append(f"| {n} | {size_mb:.0f} | {peak:.0f} | {wall:.0f} | {rate:.0f} |")
        print(rows[-1], flush=True)
    growth = results[SIZES[-1]]["peak_rss_mb"] / results[SIZES[0]]["peak_rss_mb"] - 1
    delivered = {w: pipeline_rate(out / f"bag_{SIZES[0]}", w) for w in (0, args.workers)}
    consumed = results[SIZES[0]]["train_images_per_s"]
    lines = [
        "## Training from long bags (`bench/bag_memory.py`)", "", f"Machine: {machine()}  ",
        f"Command: `{command_line()}`  ",
        f"640x480 JPEG CompressedImage bags ({VIEWS} rendered views cycled, 30 Hz, a pose per frame); one epoch "
        f"each, trainer settings `{' '.join(SETTINGS)} --workers {args.workers}`; wall time "
        f"{time.perf_counter() - start:.0f} s.", "",
        "| frames | bag MB | peak memory MB | wall s (open, cache, 1 epoch) | training images/s |",
        "|---|---|---|---|---|", *rows, "",
        f"- Peak memory from {SIZES[0]} to {SIZES[-1]} frames: {growth * 100:+.1f}% (target < +20%: "
        f"{'met' if growth < 0.2 else 'NOT met'}).",
        f"- Data pipeline alone (frame cache -> crops -> batches of 32): {delivered[0]:.0f} images/s in the "
        f"training process, {delivered[args.workers]:.0f} images/s with {args.workers} workers, against "
        f"{consumed:.0f} images/s consumed by training: {delivered[args.workers] / consumed:.1f}x (target >= 3x: "
        f"{'met' if delivered[args.workers] >= 3 * consumed else 'NOT met'}).",
    ]
    write_section("bag_memory", "\n".join(lines))
    print("\n".join(lines))
    save_json("bag_memory", {"runs": {str(k): v for k, v in results.items()}, "growth": growth,
                             "pipeline_images_per_s": {str(k): v for k, v in delivered.items()},
                             "train_images_per_s": consumed})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
