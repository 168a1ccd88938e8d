"""What the training benchmarks share: run the trainer, evaluate a run, format timing tables."""
from __future__ import annotations

import argparse
import dataclasses
import json
import resource
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from eposenet_core.runtime.checkpoint import load_checkpoint
from eposenet_core.data.datasets.base import PoseDataset
from eposenet_core.evaluation.inference import predict_dataset
from eposenet_core.evaluation.metrics import PoseErrors
from eposenet_core.runtime.loader import load_pose_model
from eposenet_core.runtime.vocabulary import Prediction
from eposenet_core.data.synthetic_scene import SyntheticSpec

RESULTS_JSON = Path(__file__).resolve().parent / "results"


def fresh(path: Path) -> Path:
    if path.exists():
        shutil.rmtree(path)
    path.mkdir(parents=True)
    return path


def train(run: Path, settings: Sequence[str], *extra: str, reuse: bool = True) -> Dict:
    """Run eposenet-train into ``run``; return training statistics from its log.

    With ``reuse``, a run that finished before (its ``timing.json`` says so) with the configuration these
    options give today is not trained again: its statistics are read back. Benchmarks share runs this way,
    a sweep killed half-way resumes from the runs it finished, and a run made before a trainer default
    changed is trained anew. A finished run that is not reused is kept beside as ``RUN.replaced`` (one
    generation: a second replacement drops the first), so a rerun does not delete the training another section
    was measured on; an unfinished one is removed.
    """
    options = ["--quiet", *settings, *extra]
    timing_file = run / "timing.json"
    if reuse and timing_file.exists() and same_config(run, options):
        print(f"reusing the finished run {run}", flush=True)
        return {**json.loads(timing_file.read_text()), **_progress(run)}
    if timing_file.exists():
        kept = run.with_name(run.name + ".replaced")
        if kept.exists():
            shutil.rmtree(kept)
        run.rename(kept)
        print(f"{run} was trained otherwise (or is not to be reused): kept as {kept}, training it anew", flush=True)
    elif run.exists():
        shutil.rmtree(run)  # unfinished: start it over
    cmd = [sys.executable, "-m", "eposenet_core.commands.train", "--out", str(run), *options]
    print("$", " ".join(["eposenet-train", *cmd[3:]]), flush=True)
    start, cpu_start = time.perf_counter(), _children_cpu_seconds()
    subprocess.run(cmd, check=True)
    wall, cpu = time.perf_counter() - start, _children_cpu_seconds() - cpu_start
    log = json.loads((run / "log.json").read_text())
    rates = [row["images_per_s"] for row in log[1:]] or [log[0]["images_per_s"]]
    timing = {**_progress(run), "images_per_s": float(np.median(rates)), "wall_s": wall, "cpu_s": cpu,
              "options": options}
    timing_file.write_text(json.dumps(timing) + "\n")
    return timing


# trainer options that say where and how fast a run goes, not what it learns
_PLACE_OPTIONS = ("out", "quiet", "device", "num_threads", "workers", "cache_dir", "dist_timeout")
# options whose default the trainer resolves once it has counted the frames, and stores resolved
_RESOLVED_OPTIONS = ("epochs",)


def same_config(run: Path, options: Sequence[str]) -> bool:
    """Whether ``run``'s last checkpoint was trained with what ``options`` mean to today's trainer (its
    defaults included; options it resolves and stores resolved, the default --epochs, are not compared). The
    checkpoint's options are read as the trainer reads them to resume: an option added since takes its
    default, which is what the run did without it (runtime/migration.py)."""
    from eposenet_core.commands.train import parse_run_args, run_options

    checkpoint = run / "last.ckpt"
    if not checkpoint.exists():
        return False
    stored = dataclasses.asdict(run_options(load_checkpoint(checkpoint)))
    wanted = dataclasses.asdict(parse_run_args([*options, "--out", str(run)]))

    def plain(value):
        if isinstance(value, Path):
            return value.resolve()  # the trainer stores its data path absolute
        return list(value) if isinstance(value, (tuple, list)) else value

    return all(plain(stored.get(key)) == plain(value) for key, value in wanted.items()
               if not (value is None and key in _RESOLVED_OPTIONS) and key not in _PLACE_OPTIONS)


def learning_options(options: Sequence[str]) -> Dict:
    """What ``options`` mean to today's trainer (its defaults included) as JSON values, without where and how
    fast it runs, the data path and the seed: a saved result keeps it, so a later comparison can tell whether
    it was made with today's defaults."""
    from eposenet_core.commands.train import parse_run_args

    parsed = dataclasses.asdict(parse_run_args([*options, "--out", "unused"]))
    kept = {key: value for key, value in parsed.items() if key not in (*_PLACE_OPTIONS, "data", "seed", "resume")}
    return json.loads(json.dumps(kept, default=str))


def _progress(run: Path) -> Dict[str, float]:
    """Epochs trained and training seconds of a finished run, from its last checkpoint: with
    --validate-every the log has a row only every few epochs, so counting rows undercounts both."""
    last = load_checkpoint(run / "last.ckpt")
    return {"epochs": int(last["epoch"]), "train_s": float(last["elapsed"])}


def _children_cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def cpu_seconds(timings) -> float:
    """Total CPU time (user + system) of the training runs behind ``timings`` (runs from before this
    figure was recorded count their wall time)."""
    return float(sum(t.get("cpu_s", t["wall_s"]) for t in timings))


def predict(run: Path, dataset: PoseDataset, checkpoint: str = "last.ckpt") -> Prediction:
    """Predictions of one of the run's checkpoints (the final one by default: the same budget for all)."""
    return predict_dataset(load_pose_model(run / checkpoint), dataset)


def evaluate(run: Path, dataset: PoseDataset) -> Dict[str, float]:
    """Summary of a run's final checkpoint on ``dataset``."""
    positions, quats, _ = predict(run, dataset)
    return PoseErrors.between(positions, quats, dataset.positions, dataset.quaternions).summary()


def save_json(name: str, data: Dict) -> None:
    """Key figures for bench/summary.py, which writes the summary atop RESULTS.md."""
    RESULTS_JSON.mkdir(exist_ok=True)
    (RESULTS_JSON / f"{name}.json").write_text(json.dumps(data, indent=1) + "\n")


@dataclass(frozen=True)
class Protocol:
    """A training regime shared by the accuracy benchmarks: trainer settings, scene, checkpoint to test."""

    name: str
    settings: Tuple[str, ...]
    spec: SyntheticSpec
    checkpoint: str
    about: str
    width: float  # the channel-matched models' width; parameter-matched ones scale it by sqrt(N)


PROTOCOLS = {
    # Small data trained to a plateau: the paper trains thousands of epochs, which 2 CPU cores reach only
    # on a few hundred small exact-size crops. best.ckpt is chosen on the held-out validation frames.
    "converged": Protocol(
        "converged", ("--image-size", "68", "--crop-size", "65", "--width", "0.25", "--mlp-dims", "128", "256",
                      "--batch-size", "32", "--lr", "1e-3", "--lr-schedule", "cosine", "--train-frames", "300",
                      "--epochs", "200", "--plateau-patience", "40", "--workers", "0", "--num-threads", "2"),
        SyntheticSpec(train_frames=300), "best.ckpt",
        "converged small-data protocol: 300 frames, of which the trainer's default split holds out validation "
        "frames (sections run before issue 19: the last 10% of each loop, 32 frames; since: the last whole "
        "loop, 37 frames), 65 px crops, lr 1e-3 decayed by a cosine to 0 at epoch 200 (so a run that does not "
        "stop earlier ends settled), stopped once the validation criterion (before issue 19 the median "
        "position error, since the score of both errors) has not improved for 40 epochs; the best validation "
        "checkpoint is tested", 0.25),
    # A new user's first run: the trainer's defaults, on a scene no setting was chosen on, at the sizes 2 CPU
    # cores force; what export takes from the run folder (last.ckpt since 2026-12-23, best.ckpt before) is tested.
    "new_user": Protocol(
        "new_user", ("--image-size", "68", "--crop-size", "65", "--train-frames", "300", "--scene-seed", "11",
                     "--workers", "0", "--num-threads", "2"),
        SyntheticSpec(seed=11, train_frames=300), "last.ckpt",
        "new-user protocol: the trainer's defaults except what 2 CPU cores force (68 px images, 65 px crops, "
        "width 0.25, 300 frames) on synthetic scene 11, which no default or benchmark was tuned on; the "
        "default validation split, last.ckpt (what export takes; best.ckpt in sections before 2026-12-23) "
        "tested", 0.25),
    # The sizes of issue 19's new-user trial (128 px, 97 px crops, width 0.5), for bench/short_run.py.
    "new_user_wide": Protocol(
        "new_user_wide", ("--image-size", "128", "--crop-size", "97", "--train-frames", "300", "--scene-seed",
                          "11", "--workers", "0", "--num-threads", "2"),
        SyntheticSpec(seed=11, train_frames=300), "last.ckpt",
        "wide new-user protocol: the trainer's defaults except the sizes issue 19's trial used on 2 CPU cores "
        "(128 px images, 97 px crops, width 0.5, 300 frames) on synthetic scene 11; the default validation "
        "split, last.ckpt (what export takes; best.ckpt in sections before 2026-12-23) tested", 0.5),
    # The earlier sweeps' budget: a fixed number of epochs on more frames, the last checkpoint tested.
    "short": Protocol(
        "short", ("--image-size", "68", "--crop-size", "65", "--width", "0.5", "--mlp-dims", "256", "512",
                  "--batch-size", "32", "--lr", "1e-3", "--lr-schedule", "cosine", "--train-frames", "800",
                  "--epochs", "20"),
        SyntheticSpec(train_frames=800), "last.ckpt",
        "short-budget protocol: 800 frames, 20 epochs of a cosine schedule from lr 1e-3, the last "
        "checkpoint tested (not converged)", 0.5),
    # Paper-scale settings for a GPU machine.
    "full": Protocol(
        "full", ("--image-size", "256", "--crop-size", "225", "--width", "1.0", "--batch-size", "64",
                 "--lr", "1e-4", "--synthetic-size", "341", "256", "--epochs", "5000", "--plateau-patience",
                 "500"),
        SyntheticSpec(width=341, height=256), "best.ckpt",
        "paper-scale protocol (GPU): 225 px crops, lr 1e-4, up to 5000 epochs with a 500-epoch plateau stop", 1.0),
}


def start_sweep(doc: str, add_options: Optional[Callable] = None, default_protocol: str = "converged",
                runs: Optional[str] = None):
    """Parse a sweep's options; return (args, run folder, protocol, start time).

    ``--resume`` reuses finished runs made with the same trainer command, here or by another benchmark
    of the same protocol (they share ``bench/runs/<protocol>``, or ``bench/runs/<runs>``); without it
    every run is trained anew.
    """
    parser = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    parser.add_argument("--protocol", choices=sorted(PROTOCOLS), default=default_protocol)
    parser.add_argument("--full", action="store_true", help="the paper-scale protocol (GPU machine)")
    parser.add_argument("--seeds", type=int, default=3, help="training seeds per model (0, 1, ...)")
    parser.add_argument("--out", type=Path, help="run folder (default: bench/runs/<protocol>)")
    parser.add_argument("--resume", action="store_true", help="reuse the finished runs in --out")
    if add_options is not None:
        add_options(parser)
    args = parser.parse_args()
    if args.seeds < 1:
        parser.error("--seeds must be >= 1")
    protocol = PROTOCOLS["full" if args.full else args.protocol]
    out = args.out or Path("bench/runs") / (runs or protocol.name)
    out.mkdir(parents=True, exist_ok=True)
    return args, out, protocol, time.perf_counter()


def seed_runs(out: Path, key: str, protocol: Protocol, options: Sequence[str], seeds: Sequence[int],
              reuse: bool) -> List[Dict]:
    """Train (or reuse) model ``key`` once per seed under ``protocol``; the runs' timings."""
    return [train(out / f"{key}_s{seed}", protocol.settings, *options, "--seed", str(seed), reuse=reuse)
            for seed in seeds]


def seed_errors(out: Path, key: str, protocol: Protocol, seeds: Sequence[int], test: PoseDataset
                ) -> Tuple[np.ndarray, np.ndarray]:
    """Per-frame position [m] and orientation [deg] errors [seeds, frames] of model ``key`` on ``test``."""
    errors = [PoseErrors.between(*predict(out / f"{key}_s{s}", test, protocol.checkpoint)[:2], test.positions,
                                 test.quaternions) for s in seeds]
    return np.stack([e.position_m for e in errors]), np.stack([e.orientation_deg for e in errors])


def validation_curves(path: Path, runs: Dict[str, Path], title: str) -> None:
    """Plot each run's validation median position error against the epoch (the plateau evidence)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    for name, run in runs.items():
        log = json.loads((run / "log.json").read_text())
        ax.plot([r["epoch"] for r in log], [r["val_median_position_m"] for r in log], label=name, linewidth=1)
    ax.set_xlabel("epoch")
    ax.set_ylabel("validation median position error [m]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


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
