"""Benchmark: the group-order sweep (the paper's T-LESS figure) on the synthetic scene.

N in {1, 4, 8, 16} with the same budget; median errors and the (0.10 m, 10 deg)
fraction against N, as a table and bench/group_order.png. Continuous SO(2)
(escnn's Fourier non-linearities) is not in the sweep: it needs a different
backbone (irrep fields, no regular-field ResNet) that this project does not build.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import evaluate, plot_lines, save_json, start_sweep, timing_table, train  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402

from eposenet_core.baselines import baseline_rows  # noqa: E402
from eposenet_core.datasets.synthetic import SyntheticDataset  # noqa: E402
from eposenet_core.metrics import format_table  # noqa: E402

ORDERS = (1, 4, 8, 16)
BENCH = Path(__file__).resolve().parent


def main() -> int:
    args, out, settings, spec, start = start_sweep(__doc__, "group_order")
    timings = {n: train(out / f"n{n}", settings, "--group-order", str(n)) for n in ORDERS}
    train_set, test = SyntheticDataset(spec, "train"), SyntheticDataset(spec, "test")
    results = {n: evaluate(out / f"n{n}", test) for n in ORDERS}
    rows = [(f"N={n}", results[n]) for n in ORDERS] + baseline_rows(train_set, test)
    table = format_table(rows)
    series = {"median position error [m]": [results[n]["median_position_m"] for n in ORDERS],
              "median orientation error [deg] / 10": [results[n]["median_orientation_deg"] / 10 for n in ORDERS],
              "fraction within 0.1 m, 10 deg": [results[n]["within_0.1m_10deg"] for n in ORDERS]}
    plot_lines(BENCH / "group_order.png", list(ORDERS), series, "group order N", "error / fraction",
               "group order sweep (synthetic scene)", logx=True)
    best = min(ORDERS, key=lambda n: results[n]["median_position_m"])
    verdict = (f"- Lowest median position error at N={best} ({results[best]['median_position_m']:.3f} m); "
               f"N=1 {results[1]['median_position_m']:.3f} m, N=8 {results[8]['median_position_m']:.3f} m.")
    body = "\n".join([
        "## Group order sweep (`bench/group_order.py`)", "", f"Machine: {machine()}  ",
        f"Command: `{command_line()}`  ",
        f"Seed {args.seed}; {len(train_set)} training / {len(test)} test frames; trainer settings "
        f"`{' '.join(settings)}`; wall time {time.perf_counter() - start:.0f} s. Continuous SO(2) was not run "
        "(not built by this project).", "", "```", table, "```", "",
        timing_table([(f"N={n}", timings[n]) for n in ORDERS]), "", verdict, "", "![group order](group_order.png)"])
    print(table)
    print(verdict)
    write_section("group_order", body)
    save_json("group_order", {"results": {str(n): results[n] for n in ORDERS}, "best": best})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
