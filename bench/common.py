"""What the training benchmarks share: run the trainer, evaluate a run, format timing tables."""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from eposenet_core.datasets.base import PoseDataset
from eposenet_core.inference import predict_dataset
from eposenet_core.metrics import PoseErrors
from eposenet_core.pose_model import load_pose_model
from eposenet_core.synthetic_scene import SyntheticSpec

RESULTS_JSON = Path(__file__).resolve().parent / "results"


def fresh(path: Path) -> Path:
    if path.exists():
        shutil.rmtree(path)
    path.mkdir(parents=True)
    return path


def train(run: Path, settings: Sequence[str], *extra: str) -> Dict:
    """Run eposenet-train into ``run``; return training statistics from its log.

    A run that finished before (its ``timing.json`` is there, as after ``--resume`` of a sweep) is not
    trained again: its statistics are read back.
    """
    timing_file = run / "timing.json"
    if timing_file.exists():
        print(f"reusing the finished run {run}", flush=True)
        return json.loads(timing_file.read_text())
    if run.exists():
        shutil.rmtree(run)  # an interrupted run: start it over so every run had the same budget
    cmd = [sys.executable, "-m", "eposenet_core.train", "--out", str(run), "--quiet", *settings, *extra]
    print("$", " ".join(["eposenet-train", *cmd[3:]]), flush=True)
    start = time.perf_counter()
    subprocess.run(cmd, check=True)
    wall = time.perf_counter() - start
    log = json.loads((run / "log.json").read_text())
    rates = [row["images_per_s"] for row in log[1:]] or [log[0]["images_per_s"]]
    timing = {"epochs": len(log), "images_per_s": float(np.median(rates)),
              "train_s": float(sum(row["epoch_seconds"] for row in log)), "wall_s": wall}
    timing_file.write_text(json.dumps(timing) + "\n")
    return timing


def predict(run: Path, dataset: PoseDataset) -> Tuple[np.ndarray, np.ndarray]:
    """Predictions of the run's final checkpoint: every model of a comparison gets the same budget."""
    return predict_dataset(load_pose_model(run / "last.ckpt"), dataset)


def evaluate(run: Path, dataset: PoseDataset) -> Dict[str, float]:
    """Summary of a run's final checkpoint on ``dataset``."""
    positions, quats = predict(run, dataset)
    return PoseErrors.between(positions, quats, dataset.positions, dataset.quaternions).summary()


def timing_table(rows: List[Tuple[str, Dict]]) -> str:
    lines = ["| model | epochs | training images/s | training s | wall s |", "|---|---|---|---|---|"]
    lines += [f"| {name} | {t['epochs']} | {t['images_per_s']:.1f} | {t['train_s']:.0f} | {t['wall_s']:.0f} |"
              for name, t in rows]
    return "\n".join(lines)


def save_json(name: str, data: Dict) -> None:
    """Key figures for bench/summary.py, which writes the summary atop RESULTS.md."""
    RESULTS_JSON.mkdir(exist_ok=True)
    (RESULTS_JSON / f"{name}.json").write_text(json.dumps(data, indent=1) + "\n")


# The sweeps' shared CPU budget: the trainer settings every model in a comparison gets.
SWEEP_SETTINGS = ["--image-size", "68", "--crop-size", "65", "--width", "0.5", "--mlp-dims", "256", "512",
                  "--batch-size", "32", "--lr", "1e-3", "--lr-schedule", "cosine", "--train-frames", "800"]
SWEEP_FULL = ["--image-size", "256", "--crop-size", "225", "--width", "1.0", "--batch-size", "64", "--lr", "1e-4",
              "--synthetic-size", "341", "256"]


def start_sweep(doc: str, name: str, add_options: Optional[Callable] = None):
    """Parse a sweep's options; return (args, fresh run folder, trainer settings, spec, start time)."""
    parser = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    parser.add_argument("--epochs", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--full", action="store_true", help="paper-scale settings (GPU machine)")
    parser.add_argument("--out", type=Path, default=Path(f"bench/runs/{name}"))
    parser.add_argument("--resume", action="store_true", help="keep the runs already finished in --out")
    if add_options is not None:
        add_options(parser)
    args = parser.parse_args()
    settings = [*(SWEEP_FULL if args.full else SWEEP_SETTINGS), "--epochs", str(args.epochs), "--seed", str(args.seed)]
    spec = SyntheticSpec(width=341, height=256) if args.full else SyntheticSpec(train_frames=800)
    out = args.out if args.resume else fresh(args.out)
    out.mkdir(parents=True, exist_ok=True)
    return args, out, settings, spec, time.perf_counter()


def plot_lines(path: Path, x, series: Dict[str, Sequence[float]], xlabel: str, ylabel: str, title: str,
               logx: bool = False) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.6, 3.8), dpi=100)
    for name, ys in series.items():
        ax.plot(x, ys, marker="o", label=name)
    if logx:
        ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
