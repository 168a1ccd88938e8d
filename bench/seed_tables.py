"""Tables and verdicts of multi-seed comparisons: mean +/- std per model, bootstrap differences."""
from __future__ import annotations

from typing import Dict, List, Sequence, Tuple

import numpy as np

from common import cpu_seconds
from results_md import command_line, machine
from stats import difference, interval_text, mean_std, verdict

Errors = Tuple[np.ndarray, np.ndarray]  # position [m], orientation [deg]; each [seeds, frames]


def within(errors: Errors, metres: float = 0.10, degrees: float = 10.0) -> Tuple[float, float]:
    """Mean and std over seeds of the fraction of frames within (metres, degrees)."""
    hits = ((errors[0] <= metres) & (errors[1] <= degrees)).mean(axis=1)
    return float(hits.mean()), float(hits.std(ddof=1)) if len(hits) > 1 else 0.0


def seed_table(rows: Sequence[Tuple[str, Errors, List[Dict]]], baselines: Dict[str, Dict[str, float]]) -> str:
    """Markdown table: per model, mean +/- std over seeds of the median errors, epochs and CPU time."""
    lines = ["| model | median position [m] | median orientation [deg] | within 0.1 m, 10 deg | epochs (mean) "
             "| training CPU s (all seeds) |", "|---|---|---|---|---|---|"]
    for name, errors, timings in rows:
        (p, ps), (o, os_), (w, ws) = mean_std(errors[0]), mean_std(errors[1]), within(errors)
        epochs = np.mean([t["epochs"] for t in timings])
        lines.append(f"| {name} | {p:.3f} +/- {ps:.3f} | {o:.2f} +/- {os_:.2f} | {w:.3f} +/- {ws:.3f} | "
                     f"{epochs:.0f} | {cpu_seconds(timings):.0f} |")
    for name, summary in baselines.items():
        lines.append(f"| {name} | {summary['median_position_m']:.3f} | {summary['median_orientation_deg']:.2f} | "
                     f"{summary['within_0.1m_10deg']:.3f} | - | - |")
    return "\n".join(lines)


AXES = ((0, " m", "position", 3), (1, " deg", "orientation", 2))


def verdicts_text(figures: Dict[str, List[float]], emphasis: str = "**") -> str:
    """'position +x m [95% lo, hi]: held; orientation ...' from {axis name: (estimate, low, high)}."""
    return "; ".join(f"{what} {interval_text(*figures[what], unit, digits)}: "
                     f"{emphasis}{verdict(figures[what][1], figures[what][2])}{emphasis}"
                     for _, unit, what, digits in AXES)


def compare_pairs(pairs: Sequence[Tuple[str, str]], labels: Dict[str, str], errors: Dict[str, Errors]
                  ) -> Tuple[List[str], Dict[str, Dict[str, List[float]]]]:
    """A finding line per pair (a, b), 'label a minus label b', and the intervals keyed 'a_minus_b'."""
    findings, figures = [], {}
    for a, b in pairs:
        line, figures[f"{a}_minus_{b}"] = compare(f"{labels[a]} minus {labels[b]}", errors[a], errors[b])
        findings.append(line)
    return findings, figures


def compare(claim: str, a: Errors, b: Errors, paired_seeds: bool = False) -> Tuple[str, Dict[str, List[float]]]:
    """One finding line for '``a`` has lower errors than ``b``' with both axes' intervals and verdicts
    (``paired_seeds``: seed k of both is one trained model, see stats.bootstrap)."""
    figures = {what: list(difference(a[axis], b[axis], paired_seeds=paired_seeds)) for axis, _, what, _ in AXES}
    return f"- {claim}: " + verdicts_text(figures), figures


def sweep_section(title: str, protocol: str, table: str, findings: Sequence[str], figure: str) -> str:
    """A seed sweep's RESULTS.md section: its machine and command, ``protocol`` (a sentence or more), the table of
    per-seed medians, the differences ``compare`` found and the validation curves in ``figure``."""
    return "\n".join([
        title, "", f"Machine: {machine()}  ", f"Command: `{command_line()}`  ", protocol, "",
        "Cells: mean +/- std over seeds of each run's median error on the test frames (the std is the "
        "seed-to-seed spread a user meets).", "", table, "",
        "Differences (first minus second; negative: the first has the lower error), 95% intervals as in the "
        "accuracy section:", "", *findings, "", f"![validation curves]({figure})"])
