"""Where a model's orientation error lies: roll about the optical axis or tilt, beside a constant roll.

On upright recordings the camera's roll barely varies, so a head that may
answer the training frames' mean roll whatever the image (the mlp head) gets
roll nearly for free; the equivariant head must read it from the image, since
its roll turns with the image's (docs/model.md, "Heads"). The equivariant head's
roll is its base orientation's roll minus its phase theta, so the split also
shows how well theta alone follows the camera's roll: the error of the roll
read as a constant minus theta (the constant fitted on the training frames),
and theta's spread against the roll's. bench/short_run.py and
bench/default_recipe.py set this split beside their tables.
"""
from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np

from error_vectors import camera_frame_errors

from eposenet_core.commands.train import load_splits, run_options
from eposenet_core.data.datasets import PoseDataset
from eposenet_core.data.synthetic_scene import camera_roll
from eposenet_core.evaluation.inference import describe_dataset
from eposenet_core.geometry import quaternion_to_matrix
from eposenet_core.runtime.checkpoint import load_checkpoint
from eposenet_core.runtime.loader import load_pose_model

INTRO = ("Where the orientation error lies (best.ckpt; medians over frames of the camera-frame error rotation's "
         "component about the optical axis, roll, and about the image axes, tilt; mean +/- std over seeds). The "
         "mlp head may answer the training frames' nearly constant roll whatever the image; the equivariant head "
         "must read the roll from the image, since its roll turns with the image's. Its roll is its base "
         "orientation's minus its phase theta; 'theta alone' is the roll error of a constant minus theta (the "
         "constant fitted on the training frames), and the spreads are the standard deviations over the test "
         "frames of theta and of the camera's roll:")


def wrapped_deg(angles: np.ndarray) -> np.ndarray:
    """Angles [deg] wrapped into [-180, 180), so a difference across the wrap is small."""
    return (angles + 180.0) % 360.0 - 180.0


def phase_reading(train_roll: np.ndarray, train_phase: np.ndarray, roll: np.ndarray, phase: np.ndarray
                  ) -> Tuple[float, float]:
    """Median roll error [deg] of reading the roll as a constant minus the phase (the constant: the training
    frames' circular mean of roll + phase), and the phase's standard deviation [deg] about its circular mean."""
    offset = np.degrees(np.angle(np.exp(1j * np.radians(train_roll + train_phase)).mean()))
    centre = np.degrees(np.angle(np.exp(1j * np.radians(phase)).mean()))
    return float(np.median(np.abs(wrapped_deg(roll + phase - offset)))), float(wrapped_deg(phase - centre).std())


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
    the image; for the equivariant head also the roll its phase alone reads (:func:`phase_reading`)."""
    rows = ["| answer | validation: roll [deg] | validation: tilt [deg] | test: roll [deg] | test: tilt [deg] "
            "| test: theta alone, roll [deg] | test: spread of theta [deg] |", "|---|---|---|---|---|---|---|"]
    constant = []
    test_rolls = rolls(test)
    for label, key in runs.items():
        cells, reading = [], []
        for seed in seeds:
            run = out / f"{key}_s{seed}"
            splits = load_splits(run_options(load_checkpoint(run / checkpoint)))
            model = load_pose_model(run / checkpoint)  # once for all three sets
            answers = {name: describe_dataset(model, dataset) for name, dataset in
                       (("train", splits.train), ("val", splits.val), ("test", test))}
            cells.append([value for name, dataset in (("val", splits.val), ("test", test)) for value in
                          roll_and_tilt(answers[name][0].quaternion, dataset.quaternions)])
            train_rolls = rolls(splits.train)
            constant.append([float(np.median(np.abs(r - train_rolls.mean()))) for r in (rolls(splits.val), test_rolls)])
            if np.any(answers["test"][2]):  # the mlp head's phase is 0: it reads no roll
                reading.append(phase_reading(train_rolls, np.degrees(answers["train"][2]), test_rolls,
                                             np.degrees(answers["test"][2])))
        cells = np.array(cells)
        spread = zip(cells.mean(0), cells.std(0, ddof=1))
        phase = (" | ".join(f"{m:.2f} +/- {sd:.2f}" for m, sd in zip(np.mean(reading, 0), np.std(reading, 0, ddof=1)))
                 if reading else "- | -")
        rows.append(f"| {label} | " + " | ".join(f"{m:.2f} +/- {sd:.2f}" for m, sd in spread) + f" | {phase} |")
    val_roll, test_roll = np.array(constant).mean(0)
    rows.append(f"| the training frames' mean roll, whatever the image | {val_roll:.2f} | - | {test_roll:.2f} | - "
                f"| - | {test_rolls.std():.2f} (the camera's roll) |")
    return "\n".join([INTRO, "", *rows])
