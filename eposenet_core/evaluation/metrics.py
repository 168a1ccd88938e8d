"""Per-frame pose errors, their summary and the printed table (the numbers every report shares)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .. import geometry

# (metres, degrees) thresholds: the fractions the relocalization literature reports.
THRESHOLDS: Tuple[Tuple[float, float], ...] = ((0.05, 5.0), (0.10, 10.0), (0.25, 2.0), (0.5, 5.0), (5.0, 10.0))


def threshold_key(metres: float, degrees: float) -> str:
    return f"within_{metres:g}m_{degrees:g}deg"


@dataclass
class PoseErrors:
    """Position (m) and orientation (deg) errors of each frame; where made from poses, also the planar ones
    [N, 2] (x-y m, yaw rad: :func:`geometry.planar_error`) that the (x, y, yaw) rejection threshold ranks."""

    position_m: np.ndarray
    orientation_deg: np.ndarray
    planar: Optional[np.ndarray] = None

    @classmethod
    def between(cls, positions: np.ndarray, quaternions: np.ndarray, positions_gt: np.ndarray,
                quaternions_gt: np.ndarray) -> "PoseErrors":
        return cls(geometry.position_error(positions, positions_gt),
                   geometry.orientation_error_deg(quaternions, quaternions_gt),
                   geometry.planar_error(positions, quaternions, positions_gt, quaternions_gt))

    def summary(self) -> Dict[str, float]:
        """Medians, means, frame count and threshold fractions (keys as in summary.json)."""
        n = len(self.position_m)
        if n == 0:
            raise ValueError("no frames to summarise")
        out: Dict[str, float] = {
            "median_position_m": float(np.median(self.position_m)),
            "median_orientation_deg": float(np.median(self.orientation_deg)),
            "mean_position_m": float(np.mean(self.position_m)),
            "mean_orientation_deg": float(np.mean(self.orientation_deg)),
            "n_frames": n,
        }
        for metres, degrees in THRESHOLDS:
            inside = (self.position_m <= metres) & (self.orientation_deg <= degrees)
            out[threshold_key(metres, degrees)] = float(inside.mean())
        return out


def mean_pose_errors(train_positions: np.ndarray, train_quaternions: np.ndarray,
                     positions_gt: np.ndarray, quaternions_gt: np.ndarray) -> PoseErrors:
    """Errors of always answering the mean training pose (chordal L2 mean of the quaternions)."""
    mean_t = np.mean(train_positions, axis=0)
    quats = geometry.canonical_quaternion(train_quaternions)
    # Principal eigenvector of sum q q^T: the rotation average that is sign-invariant.
    _, vectors = np.linalg.eigh(quats.T @ quats)
    mean_q = geometry.canonical_quaternion(vectors[:, -1])
    n = len(positions_gt)
    return PoseErrors.between(np.tile(mean_t, (n, 1)), np.tile(mean_q, (n, 1)), positions_gt, quaternions_gt)


def format_table(rows: Sequence[Tuple[str, Dict[str, float]]]) -> str:
    """A fixed-width table with one row per (name, summary)."""
    headers = ["model", "median m", "median deg", "mean m", "mean deg"] + \
        [f"{m:g}m/{d:g}deg" for m, d in THRESHOLDS] + ["frames"]
    lines: List[List[str]] = [headers]
    for name, s in rows:
        lines.append([name, f"{s['median_position_m']:.3f}", f"{s['median_orientation_deg']:.2f}",
                      f"{s['mean_position_m']:.3f}", f"{s['mean_orientation_deg']:.2f}"]
                     + [f"{100 * s[threshold_key(m, d)]:.1f}%" for m, d in THRESHOLDS]
                     + [str(int(s["n_frames"]))])
    widths = [max(len(line[i]) for line in lines) for i in range(len(headers))]
    text = ["  ".join(cell.rjust(w) if i else cell.ljust(w) for i, (cell, w) in enumerate(zip(line, widths)))
            for line in lines]
    text.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(text)
