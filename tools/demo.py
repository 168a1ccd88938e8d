"""`make demo`: the whole product on a fresh machine, in one command.

Renders the camera-like room world (docs/worlds.md) into a mapping bag and a
test bag of another route, trains E-PoseNet on
the CPU, exports it (with its retrieval data and a localization map), starts the localizer node,
replays the test bag live through it and prints the error table beside the
mean-pose baseline. Every
artefact lands in one output folder, named at the end.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

BIN = Path(sys.executable).parent
# the trainer's defaults but for what a CPU forces: small images, a narrow network
TRAIN_SETTINGS = ["--image-size", "68", "--crop-size", "65", "--width", "0.5", "--mlp-dims", "256", "512"]
# the room world at 320x240 and 7 Hz: about 270 mapping and 86 test frames, rendered in about a minute
WORLD_SETTINGS = ["--world", "room", "--width", "320", "--rate", "7"]


def step(title: str, cmd, start: float, **kwargs) -> None:
    print(f"\n[demo {time.perf_counter() - start:5.0f} s] {title}\n  $ {' '.join(map(str, cmd))}", flush=True)
    subprocess.run([str(c) for c in cmd], check=True, **kwargs)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("demo_out"))
    parser.add_argument("--epochs", type=int, default=60)
    parser.add_argument("--time-budget", type=float, default=540.0, help="training-time cap in seconds")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    start = time.perf_counter()
    if args.out.exists():
        shutil.rmtree(args.out)
    args.out.mkdir(parents=True)
    bags, run, model, replay = args.out / "bags", args.out / "run", args.out / "model.onnx", args.out / "replay"
    step("1/6 rendering the camera-like room into rosbag2 MCAP bags (the mapping route and a test route)",
         [BIN / "eposenet-synth", bags, "--format", "mcap", "--scene-seed", str(args.seed), *WORLD_SETTINGS],
         start)
    step(f"2/6 training E-PoseNet (N=8) on the CPU: {args.epochs} epochs, at most {args.time_budget:.0f} s",
         [BIN / "eposenet-train", bags / "train", "--out", run,
          "--epochs", str(args.epochs), "--time-budget", str(args.time_budget), "--seed", str(args.seed),
          *TRAIN_SETTINGS], start)
    # the run folder means last.ckpt, the end of the cosine schedule (docs/training.md, "The run folder")
    step("3/6 exporting the escnn model to ONNX with its retrieval data and, as the bag records camera_info, a "
         "localization map (the node runs it with onnxruntime, without torch)",
         [BIN / "eposenet-export", run, "-o", model], start,
         stdout=subprocess.DEVNULL)
    env = dict(os.environ, ROS_DOMAIN_ID=os.environ.get("ROS_DOMAIN_ID", "42"),
               ROS_AUTOMATIC_DISCOVERY_RANGE=os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"))
    step("4/6 starting the localizer node and replaying the test bag live through it over DDS",
         [BIN / "replay", bags / "test", "--image-topic", "/camera/image_raw", "--gt-topic", "/ground_truth/pose",
          "--out", replay, "--live", "--model", model, "--rate", "2", "--mean-pose-from", bags / "train"],
         start, env=env)
    # the same file offline: regression, lookup, refined and geometric pose side by side
    step("5/6 evaluating the file's four answers beside the baselines",
         [BIN / "eposenet-eval", model, bags / "test", "--out", args.out / "eval", "--train-data", bags / "train"],
         start)
    summary = json.loads((args.out / "summary.json").read_text())
    baseline = summary["mean_pose_baseline"]
    ratio = summary["median_position_m"] / baseline["median_position_m"]
    print(f"\n[demo {time.perf_counter() - start:5.0f} s] 6/6 done")
    print(f"  median position error {summary['median_position_m']:.3f} m = {ratio:.2f} x the mean-pose "
          f"baseline's {baseline['median_position_m']:.3f} m; median orientation error "
          f"{summary['median_orientation_deg']:.2f} deg (baseline {baseline['median_orientation_deg']:.2f} deg)")
    print(f"  frames sent {summary['frames_sent']}, localized {summary['frames_localized']}, "
          f"dropped {summary['frames_dropped']}")
    print(f"  everything is in {args.out.resolve()}/: bags/ (train, test), run/ (checkpoints, log, curves.png), "
          f"model.onnx, replay/ (estimates bag), summary.json, errors.csv, trajectory.png, error_cdf.png "
          f"and eval/ (its four answers)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
