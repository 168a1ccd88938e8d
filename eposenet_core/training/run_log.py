"""A training run's epoch log: the rows, which epoch was best, and the files written from them."""
from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path
from typing import Any, Dict, List

import numpy as np

from ..evaluation.reports import plot_training_curves
from .selection import SCORE_KEY

BEST_KEY = SCORE_KEY  # what best.ckpt and the plateau stop are judged on (see training/selection.py)
PLOT_PERIOD = 20.0  # seconds between redraws of curves.png: short epochs would spend a fifth of a second each


class RunLog:
    """Epoch rows of one run (log.json, log.csv, curves.png) and the best validation error so far."""

    def __init__(self, run_dir: Path, rows: List[Dict[str, Any]] = (), best: float = math.inf):
        self.run_dir = Path(run_dir)
        self.rows = list(rows)
        # rows without a score (runtime/migration.py) choose no best: such a run chooses its best anew
        errors = [row.get(BEST_KEY, math.inf) for row in self.rows]
        self.best_index = int(np.argmin(errors)) if errors and min(errors) < math.inf else -1
        self.best = float(best) if self.best_index >= 0 or not self.rows else math.inf
        self._plotted_at = time.monotonic()  # the first plot after PLOT_PERIOD: runs of a few seconds plot once
        self._plotted_rows = -1

    def add(self, row: Dict[str, Any]) -> bool:
        """Append an epoch's row; True when it is the best so far."""
        self.rows.append(row)
        improved = row[BEST_KEY] < self.best
        if improved:
            self.best, self.best_index = row[BEST_KEY], len(self.rows) - 1
        return improved

    def epochs_without_improvement(self) -> int:
        """Epochs trained between the best validation and the last one logged (rows may be several epochs
        apart with --validate-every; a resumed run counts on from its log)."""
        if not self.rows or self.best_index < 0:
            return 0
        return self.rows[-1]["epoch"] - self.rows[self.best_index]["epoch"]

    def write(self, final: bool = False) -> None:
        """log.json and log.csv every time; curves.png at most every PLOT_PERIOD, and always when ``final``
        (unless it already shows every row)."""
        if not self.rows:
            return
        (self.run_dir / "log.json").write_text(json.dumps(self.rows, indent=1) + "\n")
        with open(self.run_dir / "log.csv", "w", newline="") as stream:
            # every key of every row: rows of a resumed run may have gained columns (see runtime/migration.py)
            columns = list(dict.fromkeys(key for row in self.rows for key in row))
            writer = csv.DictWriter(stream, fieldnames=columns, restval="")
            writer.writeheader()
            writer.writerows(self.rows)
        if len(self.rows) == self._plotted_rows:
            return
        if final or time.monotonic() - self._plotted_at >= PLOT_PERIOD:
            plot_training_curves(self.run_dir / "curves.png", self.rows)
            self._plotted_at, self._plotted_rows = time.monotonic(), len(self.rows)
