"""Evaluation outputs on disk: summary.json, errors.csv, trajectory.png and error_cdf.png."""
from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Dict, Optional, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

from .metrics import PoseErrors  # noqa: E402
from .tum import write_tum  # noqa: E402


def write_report(out_dir: Path, errors: PoseErrors, positions: np.ndarray, positions_gt: np.ndarray,
                 summary: Dict, stamps_ns: Optional[Sequence[int]] = None, title: str = "",
                 sigma: Optional[np.ndarray] = None, quaternions: Optional[np.ndarray] = None,
                 quaternions_gt: Optional[np.ndarray] = None) -> None:
    """Write the evaluation files into ``out_dir``; ``sigma`` [N, 2] (a model with uncertainty) adds
    each frame's predicted position [m] and orientation [deg] standard deviation beside its errors, and the
    orientations add the two trajectories as TUM files for evo (estimate.tum, ground_truth.tum)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if quaternions is not None and quaternions_gt is not None:
        write_tum(out / "estimate.tum", positions, quaternions, stamps_ns)
        write_tum(out / "ground_truth.tum", positions_gt, quaternions_gt, stamps_ns)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    with open(out / "errors.csv", "w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(["frame", "stamp_ns", "position_error_m", "orientation_error_deg",
                         *(["position_sigma_m", "orientation_sigma_deg"] if sigma is not None else []),
                         "x", "y", "z", "x_gt", "y_gt", "z_gt"])
        for i in range(len(errors.position_m)):
            stamp = "" if stamps_ns is None else int(stamps_ns[i])
            spread = [] if sigma is None else [f"{sigma[i, 0]:.6f}", f"{np.degrees(sigma[i, 1]):.6f}"]
            writer.writerow([i, stamp, f"{errors.position_m[i]:.6f}", f"{errors.orientation_deg[i]:.6f}", *spread,
                             *(f"{v:.6f}" for v in positions[i]), *(f"{v:.6f}" for v in positions_gt[i])])
    plot_trajectory(out / "trajectory.png", positions, positions_gt, title)
    plot_error_cdf(out / "error_cdf.png", errors, title)


def plot_trajectory(path: Path, positions: np.ndarray, positions_gt: np.ndarray, title: str = "") -> None:
    """Top-down (x, y) view of ground truth and estimates, with a line joining each pair."""
    fig, ax = plt.subplots(figsize=(6.4, 5.2), dpi=110)
    for p, g in zip(positions, positions_gt):
        ax.plot([g[0], p[0]], [g[1], p[1]], color="0.8", linewidth=0.6, zorder=1)
    ax.plot(positions_gt[:, 0], positions_gt[:, 1], ".", color="tab:green", markersize=4, label="ground truth")
    ax.plot(positions[:, 0], positions[:, 1], ".", color="tab:red", markersize=4, label="E-PoseNet estimate")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    ax.set_title(title or "trajectory (top view)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_error_cdf(path: Path, errors: PoseErrors, title: str = "") -> None:
    """Cumulative distributions of position and orientation errors."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), dpi=110)
    for ax, values, label in ((axes[0], errors.position_m, "position error [m]"),
                              (axes[1], errors.orientation_deg, "orientation error [deg]")):
        v = np.sort(values)
        ax.plot(v, np.arange(1, len(v) + 1) / len(v))
        ax.set_xlabel(label)
        ax.set_ylabel("fraction of frames")
        ax.grid(True, alpha=0.3)
        ax.set_ylim(0, 1)
    fig.suptitle(title or "error CDF")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_training_curves(path: Path, log: Sequence[Dict]) -> None:
    """Training loss and validation median errors against epoch."""
    epochs = [row["epoch"] for row in log]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4), dpi=100)
    axes[0].plot(epochs, [row["train_loss"] for row in log])
    axes[0].set_title("training loss")
    axes[1].plot(epochs, [row["val_median_position_m"] for row in log])
    axes[1].set_title("validation median position error [m]")
    axes[2].plot(epochs, [row["val_median_orientation_deg"] for row in log])
    axes[2].set_title("validation median orientation error [deg]")
    for ax in axes:
        ax.set_xlabel("epoch")
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
