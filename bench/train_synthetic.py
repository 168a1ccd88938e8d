"""Benchmark: E-PoseNet (N=8) against the classical N=1 PoseNet on the default synthetic scene.

Both train with the same budget (epochs, images, image size, optimiser) and are
evaluated on the synthetic test trajectories beside the mean-pose and
nearest-neighbour baselines. Prints one table and writes its section of
bench/RESULTS.md.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import evaluate, fresh, save_json, timing_table, train  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402

from eposenet_core.baselines import baseline_rows  # noqa: E402
from eposenet_core.datasets.synthetic import SyntheticDataset  # noqa: E402
from eposenet_core.metrics import format_table  # noqa: E402
from eposenet_core.synthetic_scene import SyntheticSpec  # noqa: E402

CPU_SETTINGS = ["--image-size", "68", "--crop-size", "65", "--width", "0.5", "--mlp-dims", "256", "512",
                "--batch-size", "32", "--lr", "1e-3", "--lr-schedule", "cosine"]
FULL_SETTINGS = ["--image-size", "256", "--crop-size", "225", "--width", "1.0", "--batch-size", "64",
                 "--lr", "1e-4", "--synthetic-size", "341", "256"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--epochs", type=int, default=60)
    parser.add_argument("--budget", type=float, default=600.0, help="training-time cap per model, seconds")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("bench/runs/train_synthetic"))
    parser.add_argument("--full", action="store_true", help="paper-scale settings (GPU machine)")
    args = parser.parse_args()
    start = time.perf_counter()
    out = fresh(args.out)
    settings = FULL_SETTINGS if args.full else CPU_SETTINGS
    spec = SyntheticSpec(width=341, height=256) if args.full else SyntheticSpec()
    common = [*settings, "--epochs", str(args.epochs), "--time-budget", str(args.budget), "--seed", str(args.seed)]
    timings = {n: train(out / f"n{n}", common, "--group-order", str(n)) for n in (8, 1)}
    train_set, test = SyntheticDataset(spec, "train"), SyntheticDataset(spec, "test")
    results = {n: evaluate(out / f"n{n}", test) for n in (8, 1)}
    rows = [("E-PoseNet N=8", results[8]), ("PoseNet N=1", results[1]), *baseline_rows(train_set, test)]
    table = format_table(rows)
    mean_pose = rows[2][1]
    ratio = results[8]["median_position_m"] / mean_pose["median_position_m"]
    better = results[8]["median_position_m"] < results[1]["median_position_m"]
    verdicts = [
        f"- N=8 median position error is {ratio:.2f} of the mean-pose baseline's (target <= 0.25): "
        f"{'met' if ratio <= 0.25 else 'not met'}.",
        f"- N=8 vs N=1 median position error: {results[8]['median_position_m']:.3f} m vs "
        f"{results[1]['median_position_m']:.3f} m: {'N=8 is better' if better else 'N=8 is NOT better'}.",
        f"- N=8 median orientation error {results[8]['median_orientation_deg']:.2f} deg (target < 10): "
        f"{'met' if results[8]['median_orientation_deg'] < 10 else 'not met'}.",
        f"- nearest-neighbour baseline: {rows[3][1]['median_position_m']:.3f} m, "
        f"{rows[3][1]['median_orientation_deg']:.2f} deg; N=8 "
        f"{'beats' if results[8]['median_position_m'] < rows[3][1]['median_position_m'] else 'does NOT beat'} it "
        f"in position.",
    ]
    body = "\n".join([
        "## Training on the synthetic scene: E-PoseNet N=8 vs PoseNet N=1 (`bench/train_synthetic.py`)", "",
        f"Machine: {machine()}  ", f"Command: `{command_line()}`  ",
        f"Seed {args.seed}, scene seed {spec.seed}; {len(train_set)} training / {len(test)} test frames "
        f"({spec.width}x{spec.height}); trainer settings `{' '.join(settings)}`, {args.epochs} epochs, "
        f"cap {args.budget:.0f} s of training per model; total wall time {time.perf_counter() - start:.0f} s.", "",
        "```", table, "```", "", timing_table([("N=8", timings[8]), ("N=1", timings[1])]), "", *verdicts])
    print(table)
    print("\n".join(verdicts))
    write_section("train_synthetic", body)
    save_json("train_synthetic", {"n8": results[8], "n1": results[1], "mean_pose": mean_pose,
                                  "nearest_neighbour": rows[3][1], "timings": timings})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
