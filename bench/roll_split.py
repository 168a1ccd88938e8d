"""Where a model's orientation error lies: roll about the optical axis or tilt, beside a constant roll.

On upright recordings the camera's roll barely varies, so a head that may
answer the training frames' mean roll whatever the image (the mlp head) gets
roll nearly for free; the equivariant head must read it from the image, since
its roll turns with the image's (docs/model.md, "Heads"). bench/short_run.py
and bench/default_recipe.py set this split beside their tables.
"""
from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np

from error_vectors import camera_frame_errors

from eposenet_core.commands.train import load_splits, run_options
from eposenet_core.data.datasets import PoseDataset
from eposenet_core.data.synthetic_scene import camera_roll
from eposenet_core.evaluation.inference import predict_dataset
from eposenet_core.geometry import quaternion_to_matrix
from eposenet_core.runtime.checkpoint import load_checkpoint
from eposenet_core.runtime.loader import load_pose_model

INTRO = ("Where the orientation error lies (best.ckpt; medians over frames of the camera-frame error rotation's "
         "component about the optical axis, roll, and about the image axes, tilt; mean +/- std over seeds). The "
         "mlp head may answer the training frames' nearly constant roll whatever the image; the equivariant head "
         "must read the roll from the image, since its roll turns with the image's:")


def roll_and_tilt(quaternions: np.ndarray, truth: np.ndarray) -> Tuple[float, float]:
    """Median roll error (about the optical axis) and median tilt error (about the image axes) [deg]."""
    vectors = np.degrees(camera_frame_errors(quaternions, truth))
    return float(np.median(np.abs(vectors[:, 2]))), float(np.median(np.linalg.norm(vectors[:, :2], axis=1)))


def rolls(dataset: PoseDataset) -> np.ndarray:
    """Camera roll [deg] of every frame of a synthetic dataset."""
    return np.degrees([camera_roll(matrix) for matrix in quaternion_to_matrix(dataset.quaternions)])


def roll_section(out: Path, runs: Dict[str, str], seeds: List[int], checkpoint: str, test: PoseDataset) -> str:
    """Where each model's orientation error lies (``runs``: label to run-folder key), on its runs' validation
    frames and on the test frames, beside a constant roll (the training frames' mean) that reads nothing from
    the image."""
    rows = ["| answer | validation: roll [deg] | validation: tilt [deg] | test: roll [deg] | test: tilt [deg] |",
            "|---|---|---|---|---|"]
    constant = []
    for label, key in runs.items():
        cells = []
        for seed in seeds:
            run = out / f"{key}_s{seed}"
            splits = load_splits(run_options(load_checkpoint(run / checkpoint)))
            model = load_pose_model(run / checkpoint)  # once for both sets
            cells.append([value for dataset in (splits.val, test) for value in
                          roll_and_tilt(predict_dataset(model, dataset).quaternion, dataset.quaternions)])
            mean_roll = rolls(splits.train).mean()
            constant.append([float(np.median(np.abs(rolls(d) - mean_roll))) for d in (splits.val, test)])
        cells = np.array(cells)
        spread = zip(cells.mean(0), cells.std(0, ddof=1))
        rows.append(f"| {label} | " + " | ".join(f"{m:.2f} +/- {sd:.2f}" for m, sd in spread) + " |")
    val_roll, test_roll = np.array(constant).mean(0)
    rows.append(f"| the training frames' mean roll, whatever the image | {val_roll:.2f} | - | {test_roll:.2f} | - |")
    return "\n".join([INTRO, "", *rows])
