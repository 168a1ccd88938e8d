"""Benchmark: what each head learns in a 40-epoch run at the sizes of issue 19's new-user trial.

Both heads of E-PoseNet N=8, the default equivariant head and the paper's mlp head, train 40 epochs with
the trainer's defaults and only the sizes that trial used on 2 CPU cores (128 px images, 97 px crops,
width 0.5; 300 frames of synthetic scene 11, which no default was tuned on); best.ckpt, what
``eposenet-export RUN`` exports, is tested. Prints and writes the table beside the lookup baselines, the
seed-paired difference of the heads, and both heads' validation curves against optimiser steps
(bench/short_run_curves.png). bench/default_recipe.py runs the same comparison at 68 px and width 0.25.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_seconds, predict, save_json, seed_errors, seed_runs, start_sweep  # noqa: E402
from default_recipe import curves  # noqa: E402
from error_vectors import camera_frame_errors  # noqa: E402
from models import Model  # noqa: E402
from results_md import write_section  # noqa: E402
from seed_tables import compare, compare_pairs, seed_table, sweep_section  # noqa: E402
from stats import mean_std  # noqa: E402

from eposenet_core.commands.train import load_splits, run_options  # noqa: E402
from eposenet_core.data.datasets import PoseDataset  # noqa: E402
from eposenet_core.data.datasets.synthetic import SyntheticDataset  # noqa: E402
from eposenet_core.data.synthetic_scene import camera_roll  # noqa: E402
from eposenet_core.geometry import quaternion_to_matrix  # noqa: E402
from eposenet_core.runtime.checkpoint import load_checkpoint  # noqa: E402
from eposenet_core.evaluation.baselines import baseline_rows, nearest_neighbour_errors  # noqa: E402

BENCH = Path(__file__).resolve().parent
EPOCHS = 40  # the length of the trial


def roll_and_tilt(quaternions: np.ndarray, truth: np.ndarray) -> Tuple[float, float]:
    """Median roll error (about the optical axis) and median tilt error (about the image axes) [deg]."""
    vectors = np.degrees(camera_frame_errors(quaternions, truth))
    return float(np.median(np.abs(vectors[:, 2]))), float(np.median(np.linalg.norm(vectors[:, :2], axis=1)))


def rolls(dataset: PoseDataset) -> np.ndarray:
    """Camera roll [deg] of every frame of a synthetic dataset."""
    return np.degrees([camera_roll(matrix) for matrix in quaternion_to_matrix(dataset.quaternions)])


def roll_rows(out: Path, models: Dict[str, Model], seeds: List[int], checkpoint: str, test: PoseDataset
              ) -> List[str]:
    """Where each head's orientation error lies, on its run's validation frames and on the test frames, beside
    a constant roll (the training frames' mean) that reads nothing from the image."""
    rows = ["| answer | validation: roll [deg] | validation: tilt [deg] | test: roll [deg] | test: tilt [deg] |",
            "|---|---|---|---|---|"]
    constant = []
    for name, model in models.items():
        cells = []
        for seed in seeds:
            run = out / f"{model.key}_s{seed}"
            splits = load_splits(run_options(load_checkpoint(run / checkpoint)))
            cells.append([value for dataset in (splits.val, test)
                          for value in roll_and_tilt(predict(run, dataset, checkpoint)[1], dataset.quaternions)])
            mean_roll = rolls(splits.train).mean()
            constant.append([float(np.median(np.abs(rolls(d) - mean_roll))) for d in (splits.val, test)])
        cells = np.array(cells)
        spread = zip(cells.mean(0), cells.std(0, ddof=1))
        rows.append(f"| {model.label} | " + " | ".join(f"{m:.2f} +/- {sd:.2f}" for m, sd in spread) + " |")
    val_roll, test_roll = np.array(constant).mean(0)
    rows.append(f"| the training frames' mean roll, whatever the image | {val_roll:.2f} | - | {test_roll:.2f} | - |")
    return rows


def main() -> int:
    args, out, protocol, start = start_sweep(__doc__, default_protocol="new_user_wide")
    seeds = list(range(args.seeds))
    length = ("--epochs", str(EPOCHS))
    models = {"default": Model(8, "equivariant", protocol.width, extra=length, tag=f"e{EPOCHS}"),
              "mlp": Model(8, "mlp", protocol.width, extra=length, tag=f"e{EPOCHS}")}
    timings = {name: [] for name in models}
    for seed in seeds:  # seed-major: an interrupted sweep resumes with both heads at the same seeds
        for name, model in models.items():
            timings[name] += seed_runs(out, model.key, protocol, model.options, [seed], args.resume)
    train_set, test = SyntheticDataset(protocol.spec, "train"), SyntheticDataset(protocol.spec, "test")
    errors = {name: seed_errors(out, model.key, protocol, seeds, test) for name, model in models.items()}
    labels = {name: model.label for name, model in models.items()}
    baselines = dict(baseline_rows(train_set, test))
    table = seed_table([(labels[n], errors[n], timings[n]) for n in errors], baselines)
    findings, figures = compare_pairs((("default", "mlp"),), labels, errors)
    thumb = nearest_neighbour_errors(train_set, test)
    thumbs = np.tile(thumb.position_m, (len(seeds), 1)), np.tile(thumb.orientation_deg, (len(seeds), 1))
    for name in models:
        line, figures[f"{name}_minus_thumbnail"] = compare(f"{labels[name]} minus the 16x12 thumbnail lookup",
                                                           errors[name], thumbs, paired_seeds=True)
        findings.append(line)
    curves(BENCH / "short_run_curves.png", {labels[n]: [out / f"{m.key}_s{seed}" for seed in seeds]
                                            for n, m in models.items()},
           f"{protocol.name} protocol, {EPOCHS} epochs, mean of {len(seeds)} seeds")
    cpu = cpu_seconds([t for name in models for t in timings[name]])
    body = sweep_section(
        "## Both heads in a 40-epoch run (`bench/short_run.py`)",
        f"Protocol: {protocol.about}; {EPOCHS} epochs. Seeds {seeds}; {len(train_set)} frames in the training "
        f"split, {len(test)} test frames. Total training CPU time {cpu:.0f} s; wall time "
        f"{time.perf_counter() - start:.0f} s.", table, findings, "short_run_curves.png")
    split = roll_rows(out, models, seeds, protocol.checkpoint, test)
    body += "\n\n" + "\n".join([
        "Where the orientation error lies (best.ckpt; medians over frames of the camera-frame error rotation's "
        "component about the optical axis, roll, and about the image axes, tilt; mean +/- std over seeds). The "
        "mlp head may answer the training frames' nearly constant roll whatever the image; the equivariant head "
        "must read the roll from the image, since its roll turns with the image's:", "", *split])
    print(table)
    print("\n".join(findings))
    print("\n".join(split))
    write_section("short_run", body)
    save_json("short_run", {"protocol": protocol.name, "seeds": seeds, "cpu_s": cpu, "intervals": figures,
                            "labels": {**labels, "thumbnail": "the 16x12 thumbnail lookup"}, "timings": timings,
                            "means": {n: [mean_std(errors[n][0])[0], mean_std(errors[n][1])[0]] for n in errors},
                            "baselines": baselines})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
