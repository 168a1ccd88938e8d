"""Benchmark: E-PoseNet (N=8) against the classical N=1 PoseNet on the default synthetic scene.

Both train with the same budget (epochs, images, image size, optimiser) and are
evaluated on the synthetic test trajectories beside the mean-pose baseline.
Prints one table and writes its section of bench/RESULTS.md.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from eposenet_core.datasets.synthetic import SyntheticDataset
from eposenet_core.inference import predict_dataset
from eposenet_core.metrics import PoseErrors, format_table, mean_pose_errors
from eposenet_core.model_io import load_inference_model
from eposenet_core.synthetic_scene import SyntheticSpec

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_md import command_line, machine, write_section  # noqa: E402

CPU_SETTINGS = ["--image-size", "68", "--crop-size", "65", "--width", "0.5", "--mlp-dims", "256", "512",
                "--batch-size", "32", "--lr", "1e-3", "--lr-schedule", "cosine"]
FULL_SETTINGS = ["--image-size", "256", "--crop-size", "224", "--width", "1.0", "--batch-size", "64",
                 "--lr", "1e-4", "--synthetic-size", "341", "256"]


def train_and_evaluate(group_order: int, settings, epochs: int, budget: float, seed: int, out: Path,
                       spec: SyntheticSpec):
    run = out / f"n{group_order}"
    cmd = [sys.executable, "-m", "eposenet_core.train", "--out", str(run), "--group-order", str(group_order),
           "--epochs", str(epochs), "--time-budget", str(budget), "--seed", str(seed), "--quiet", *settings]
    print("$", " ".join(cmd[1:]), flush=True)
    start = time.perf_counter()
    subprocess.run(cmd, check=True)
    wall = time.perf_counter() - start
    log = json.loads((run / "log.json").read_text())
    model = load_inference_model(run)
    test = SyntheticDataset(spec, "test")
    positions, quats = predict_dataset(model, test, model.preprocessing)
    summary = PoseErrors.between(positions, quats, test.positions, test.quaternions).summary()
    rates = [row["images_per_s"] for row in log[1:]] or [log[0]["images_per_s"]]
    training_s = sum(row["epoch_seconds"] for row in log)
    return summary, {"epochs": len(log), "images_per_s": float(np.median(rates)), "train_s": training_s,
                     "wall_s": wall}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--epochs", type=int, default=70)
    parser.add_argument("--budget", type=float, default=600.0, help="training-time cap per model, seconds")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("bench/runs/train_synthetic"))
    parser.add_argument("--full", action="store_true", help="paper-scale settings (GPU machine)")
    args = parser.parse_args()
    if args.out.exists():
        import shutil
        shutil.rmtree(args.out)
    settings = FULL_SETTINGS if args.full else CPU_SETTINGS
    spec = SyntheticSpec(width=341, height=256) if args.full else SyntheticSpec()
    start = time.perf_counter()
    results = {n: train_and_evaluate(n, settings, args.epochs, args.budget, args.seed, args.out, spec)
               for n in (8, 1)}
    train = SyntheticDataset(spec, "train")
    test = SyntheticDataset(spec, "test")
    baseline = mean_pose_errors(train.positions, train.quaternions, test.positions, test.quaternions).summary()
    rows = [("E-PoseNet N=8", results[8][0]), ("PoseNet N=1", results[1][0]), ("mean training pose", baseline)]
    table = format_table(rows)
    speed = "\n".join(f"| N={n} | {r[1]['epochs']} | {r[1]['images_per_s']:.1f} | {r[1]['train_s']:.0f} | "
                      f"{r[1]['wall_s']:.0f} |" for n, r in results.items())
    ratio = results[8][0]["median_position_m"] / baseline["median_position_m"]
    verdicts = [
        f"- N=8 median position error is {ratio:.2f} of the mean-pose baseline's (target <= 0.25): "
        f"{'met' if ratio <= 0.25 else 'not met'}.",
        f"- N=8 vs N=1 median position error: {results[8][0]['median_position_m']:.3f} m vs "
        f"{results[1][0]['median_position_m']:.3f} m: "
        f"{'N=8 is better' if results[8][0]['median_position_m'] < results[1][0]['median_position_m'] else 'N=8 is NOT better'}.",
        f"- N=8 median orientation error {results[8][0]['median_orientation_deg']:.2f} deg (target < 10): "
        f"{'met' if results[8][0]['median_orientation_deg'] < 10 else 'not met'}.",
    ]
    body = "\n".join([
        "## Training on the synthetic scene: E-PoseNet N=8 vs PoseNet N=1 (`bench/train_synthetic.py`)",
        "",
        f"Machine: {machine()}  ",
        f"Command: `{command_line()}`  ",
        f"Seed {args.seed}, scene seed {spec.seed}; {len(train)} training / {len(test)} test frames "
        f"({spec.width}x{spec.height}); trainer settings `{' '.join(settings)}`, {args.epochs} epochs, "
        f"cap {args.budget:.0f} s per model; total wall time {time.perf_counter() - start:.0f} s.",
        "",
        "```", table, "```", "",
        "| model | epochs | training images/s | training s | wall s |", "|---|---|---|---|---|", speed, "",
        *verdicts,
    ])
    print(table)
    print("\n".join(verdicts))
    write_section("train_synthetic", body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
