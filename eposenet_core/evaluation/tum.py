"""TUM trajectory files, the format evo and the TUM RGB-D tools read: one pose per line,
``timestamp tx ty tz qx qy qz qw`` (seconds; the quaternion scalar last, unlike eposenet_core's (w, x, y, z))."""
from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence

import numpy as np


def write_tum(path: Path, positions: np.ndarray, quaternions_wxyz: np.ndarray,
              stamps_ns: Optional[Sequence[int]] = None) -> None:
    """Write one trajectory; frames without stamps (a 7-Scenes folder) are timed by their index, 1 s apart,
    so that an estimate and its ground truth written alike pair one to one."""
    positions = np.asarray(positions, dtype=np.float64)
    quaternions = np.asarray(quaternions_wxyz, dtype=np.float64)
    stamps = np.arange(len(positions), dtype=np.int64) * 1_000_000_000 if stamps_ns is None else \
        np.asarray(stamps_ns, dtype=np.int64)
    with open(path, "w") as stream:
        for stamp, p, q in zip(stamps, positions, quaternions):
            seconds, nanoseconds = divmod(int(stamp), 1_000_000_000)
            stream.write(f"{seconds}.{nanoseconds:09d} {p[0]:.9f} {p[1]:.9f} {p[2]:.9f} "
                         f"{q[1]:.9f} {q[2]:.9f} {q[3]:.9f} {q[0]:.9f}\n")
