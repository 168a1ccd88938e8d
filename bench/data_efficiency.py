"""Benchmark: data efficiency. N=8 and N=1 train on 10, 25, 50 and 100% of the training frames
(evenly spaced through the trajectories) with the same settings and the same number of images seen
(epochs scaled by 1/fraction; ``--same-epochs`` keeps the epochs instead); errors against the
fraction go to bench/data_efficiency.png."""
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

FRACTIONS = (0.1, 0.25, 0.5, 1.0)
BENCH = Path(__file__).resolve().parent


def main() -> int:
    def options(parser):
        parser.add_argument("--same-epochs", action="store_true",
                            help="train every fraction for --epochs (fewer images seen for small fractions)")

    args, out, settings, spec, start = start_sweep(__doc__, "data_efficiency", options)
    runs = {(n, f): out / f"n{n}_f{int(f * 100)}" for n in (8, 1) for f in FRACTIONS}

    def epochs(fraction: float) -> str:
        return str(args.epochs if args.same_epochs else int(round(args.epochs / fraction)))

    # later options win: the per-fraction epoch count overrides the shared one
    timings = {key: train(run, settings, "--group-order", str(key[0]), "--train-fraction", str(key[1]),
                          "--epochs", epochs(key[1])) for key, run in runs.items()}
    train_set, test = SyntheticDataset(spec, "train"), SyntheticDataset(spec, "test")
    results = {key: evaluate(run, test) for key, run in runs.items()}
    rows = [(f"N={n}, {int(f * 100)}% of frames", results[(n, f)]) for n in (8, 1) for f in FRACTIONS]
    rows += baseline_rows(train_set, test)
    table = format_table(rows)
    plot_lines(BENCH / "data_efficiency.png", [100 * f for f in FRACTIONS],
               {f"N={n}": [results[(n, f)]["median_position_m"] for f in FRACTIONS] for n in (8, 1)},
               "training frames used [%]", "median position error [m]", "data efficiency (synthetic scene)", logx=True)
    verdicts = [f"- {int(f * 100)}% ({round(len(train_set) * f)} frames): N=8 "
                f"{results[(8, f)]['median_position_m']:.3f} m vs N=1 {results[(1, f)]['median_position_m']:.3f} m"
                for f in FRACTIONS]
    body = "\n".join([
        "## Data efficiency (`bench/data_efficiency.py`)", "", f"Machine: {machine()}  ",
        f"Command: `{command_line()}`  ",
        f"Seed {args.seed}; fractions of {len(train_set)} training frames, {len(test)} test frames; trainer "
        f"settings `{' '.join(settings)}`, epochs per fraction "
        f"{', '.join(f'{int(f * 100)}%: {epochs(f)}' for f in FRACTIONS)} "
        f"({'same epochs' if args.same_epochs else 'same number of images seen'}); "
        f"wall time {time.perf_counter() - start:.0f} s.", "",
        "```", table, "```", "", timing_table([(f"N={n} {int(f * 100)}%", timings[(n, f)]) for n, f in runs]), "",
        *verdicts, "", "![data efficiency](data_efficiency.png)"])
    print(table)
    print("\n".join(verdicts))
    write_section("data_efficiency", body)
    save_json("data_efficiency", {f"n{n}_f{int(f * 100)}": results[(n, f)] for n, f in runs})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
