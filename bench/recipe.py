"""Benchmark: which training-recipe options earn a place among the defaults (EMA of the weights, colour jitter).

The default E-PoseNet (N=8, equivariant head) trains once per seed under the
converged protocol as it is (the runs bench/retrieval.py shares), with
``--ema 0.99`` and with ``--colour-jitter 0.3``. Each run's best checkpoint
answers the test frames (a trajectory the training never took) clean and
under the lighting shift (data/scene_shifts.py), by its regression and by the
retrieval-refined pose (appearance keys, built as ``eposenet-export
--retrieval`` builds them); the 16x12 thumbnail lookup is beside every row.
An option's verdict is its difference to the plain recipe (Welch's across
runs, so different trainings of one seed are not paired) and its
seed-to-seed spread, the lottery a user meets.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_seconds, save_json, seed_runs, start_sweep  # noqa: E402
from models import Model  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402
from retrieval import run_answers, stacked  # noqa: E402
from seed_tables import compare  # noqa: E402
from stats import mean_std  # noqa: E402

from eposenet_core.data.datasets.synthetic import SyntheticDataset  # noqa: E402
from eposenet_core.data.scene_shifts import ShiftedDataset  # noqa: E402
from eposenet_core.evaluation.baselines import nearest_neighbour_errors  # noqa: E402
from eposenet_core.runtime.named_outputs import REFINED, REGRESSION  # noqa: E402

OPTIONS = {"plain": ((), "the plain recipe"), "ema": (("--ema", "0.99"), "--ema 0.99"),
           "jitter": (("--colour-jitter", "0.3"), "--colour-jitter 0.3")}
TESTS = {"clean": "test frames", "lighting": "test frames under the lighting shift"}
ANSWERS = {REGRESSION: "regression", REFINED: "retrieval-refined"}


def main() -> int:
    args, out, protocol, start = start_sweep(__doc__)
    # 3x3 kernels: the options were measured on the default model before e2wrn's 5x5 kernels became the default
    model = Model(8, "equivariant", protocol.width, kernels="resnet")
    seeds = list(range(args.seeds))
    timings: Dict[str, List[Dict]] = {name: [] for name in OPTIONS}
    for seed in seeds:  # seed-major, so an interrupted sweep is even
        for name, (extra, _) in OPTIONS.items():
            key = model.key if not extra else f"{model.key}_{name}"
            timings[name] += seed_runs(out, key, protocol, [*model.options, *extra], [seed], args.resume)
    train_set = SyntheticDataset(protocol.spec, "train")
    clean = SyntheticDataset(protocol.spec, "test")
    tests = {"clean": clean, "lighting": ShiftedDataset(clean, "lighting")}
    errors: Dict[str, Dict[str, Dict[str, Tuple[np.ndarray, np.ndarray]]]] = {}
    for name, (extra, _) in OPTIONS.items():
        key = model.key if not extra else f"{model.key}_{name}"
        per_run = [run_answers(out / f"{key}_s{s}", tests, protocol.checkpoint)[0] for s in seeds]
        errors[name] = {t: {a: stacked([r[t][a] for r in per_run]) for a in ANSWERS} for t in tests}
    lines = ["| recipe | answer | " + " | ".join(f"{about}: m, deg" for about in TESTS.values()) + " |",
             "|---|---|" + "---|" * len(TESTS)]
    means: Dict[str, Dict] = {}
    for name, (_, label) in OPTIONS.items():
        for answer, answer_label in ANSWERS.items():
            cells = []
            for test in tests:
                (p, ps), (o, os_) = (mean_std(e) for e in errors[name][test][answer])
                cells.append(f"{p:.3f} +/- {ps:.3f}, {o:.1f} +/- {os_:.1f}")
                means.setdefault(name, {}).setdefault(test, {})[answer] = [p, o, ps]
            lines.append(f"| {label} | {answer_label} | " + " | ".join(cells) + " |")
    thumbs = {t: nearest_neighbour_errors(train_set, d) for t, d in tests.items()}
    lines.append("| nearest neighbour (16x12 px) | - | " + " | ".join(
        f"{np.median(thumbs[t].position_m):.3f}, {np.median(thumbs[t].orientation_deg):.1f}" for t in tests) + " |")
    findings, figures = [], {}
    for name, (_, label) in OPTIONS.items():
        if name == "plain":
            continue
        for test, about in TESTS.items():
            for answer, answer_label in ANSWERS.items():
                key = f"{name}:{test}:{answer}"
                line, figures[key] = compare(f"{label} minus the plain recipe, {answer_label}, {about}",
                                             errors[name][test][answer], errors["plain"][test][answer])
                findings.append(line)
    cpu = cpu_seconds([t for ts in timings.values() for t in ts])
    body = "\n".join([
        "## Training recipe (`bench/recipe.py`)", "", f"Machine: {machine()}  ", f"Command: `{command_line()}`  ",
        f"Protocol: {protocol.about}. The default E-PoseNet ({model.label}); seeds {seeds}; trainer settings "
        f"`{' '.join(protocol.settings)}`. Training CPU time {cpu:.0f} s; wall time "
        f"{time.perf_counter() - start:.0f} s.", "",
        "Cells: mean +/- std over seeds of each run's median position and orientation error (the std is the "
        "seed-to-seed spread).", "", *lines, "",
        "Differences to the plain recipe (negative: the option has the lower error), 95% intervals the wider of a "
        "bootstrap over seeds and frames and Welch's t over per-seed medians:", "", *findings])
    print(body)
    write_section("recipe", body)
    save_json("recipe", {"protocol": protocol.name, "seeds": seeds, "cpu_s": cpu, "intervals": figures,
                         "means": means, "timings": timings})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
