"""Benchmark: training speed with and without DataLoader worker processes on this machine's CPU.

The same short run (the new-user protocol, 12 epochs, at widths 0.25 and 1)
is trained with ``--workers 0`` and ``--workers 2`` in turn, twice each,
interleaved so drift in the machine's speed hits both; the figure is each
run's median training images/s (the trainer's own log, first epoch excluded)
and the ratio of the two settings' means. It chose the trainer's CPU default
of no workers.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import PROTOCOLS, train  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402

SETTINGS = tuple(option for option in PROTOCOLS["new_user"].settings)
WORKERS = (0, 2)
WIDTHS = (0.25, 1.0)


def median_rate(run: Path) -> float:
    rows = json.loads((run / "log.json").read_text())[1:]
    return float(np.median([row["images_per_s"] for row in rows]))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("bench/runs/loader_workers"))
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    # the protocol's own --workers 0 is replaced by each setting (a later option wins)
    rates = {(width, w): [] for width in WIDTHS for w in WORKERS}
    for repeat in range(args.repeats):
        for width, workers in rates:
            run = args.out / f"w{width:g}_workers{workers}_r{repeat}"
            train(run, SETTINGS, "--width", f"{width:g}", "--epochs", "12", "--workers", str(workers), reuse=False)
            rates[width, workers].append(median_rate(run))
    lines = ["| width | --workers | median training images/s per run | mean |", "|---|---|---|---|"]
    for (width, workers), values in rates.items():
        lines.append(f"| {width:g} | {workers} | {', '.join(f'{v:.0f}' for v in values)} | {np.mean(values):.0f} |")
    ratios = ", ".join(f"{np.mean(rates[width, 0]) / np.mean(rates[width, 2]):.2f}x at width {width:g}"
                       for width in WIDTHS)
    body = "\n".join([
        "## DataLoader workers on the CPU (`bench/loader_workers.py`)", "",
        f"Machine: {machine()}  ", f"Command: `{command_line()}`  ",
        f"The new-user protocol's run (`{' '.join(SETTINGS)}`), 12 epochs, once per setting and repeat, "
        "interleaved.", "", *lines, "",
        f"Without workers training ran {ratios} the rate with two: on the CPU they compete with training "
        "for the cores, so the trainer's default there is 0 (2 on a GPU, which they keep fed)."])
    print(body)
    write_section("loader_workers", body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
