"""Benchmark: E-PoseNet against the classical baselines a user would pick, on the synthetic scene.

E-PoseNet N=8 with the roll-equivariant head (the default), with the paper's
MLP head, parameter-matched (width times sqrt 8) and with escnn's e2wrn 5x5
kernels, against escnn's N=1 basis and torchvision's ResNet18, every model
trained once per seed under one protocol (default: the converged small-data
one; ``--protocol short`` is the earlier fixed budget). Prints and writes a
table of mean +/- std over seeds, 95% bootstrap intervals of each difference
(bench/stats.py) and the validation curves (bench/validation_curves.png).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_seconds, save_json, seed_errors, seed_runs, start_sweep, validation_curves  # noqa: E402
from models import Model, parameter_matched  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402
from seed_tables import compare_pairs, seed_table  # noqa: E402
from stats import mean_std  # noqa: E402

from eposenet_core.evaluation.baselines import baseline_rows  # noqa: E402
from eposenet_core.data.datasets.synthetic import SyntheticDataset  # noqa: E402

BENCH = Path(__file__).resolve().parent


def models(width: float):
    return {
        "n8_eq": Model(8, "equivariant", width),
        "n8_eq_3x3": Model(8, "equivariant", width, kernels="resnet"),
        "n8_mlp_3x3": Model(8, "mlp", width, kernels="resnet"),
        "n8_eq_pm_3x3": parameter_matched(8, width, kernels="resnet"),
        "n1": Model(1, "mlp", width),
        "resnet18": Model(1, "mlp", width, backbone="resnet18"),
    }


def main() -> int:
    args, out, protocol, start = start_sweep(__doc__)
    seeds = list(range(args.seeds))
    chosen = models(protocol.width)
    # seed-major order: an interrupted sweep (resumed with --resume) has every model at the same seeds
    timings = {name: [] for name in chosen}
    for seed in seeds:
        for name, model in chosen.items():
            timings[name] += seed_runs(out, model.key, protocol, model.options, [seed], args.resume)
    train_set, test = SyntheticDataset(protocol.spec, "train"), SyntheticDataset(protocol.spec, "test")
    errors = {name: seed_errors(out, model.key, protocol, seeds, test) for name, model in chosen.items()}
    baselines = dict(baseline_rows(train_set, test))
    table = seed_table([(m.label, errors[n], timings[n]) for n, m in chosen.items()], baselines)
    claims = [("n8_eq", "n1"), ("n8_eq", "resnet18"), ("n8_eq", "n8_eq_3x3"), ("n8_eq_3x3", "n1"),
              ("n8_mlp_3x3", "n1"), ("n8_eq_pm_3x3", "n1"), ("n8_eq_3x3", "n8_mlp_3x3")]
    findings, figures = compare_pairs(claims, {n: m.label for n, m in chosen.items()}, errors)
    validation_curves(BENCH / "validation_curves.png", {chosen[n].label: out / f"{chosen[n].key}_s0" for n in chosen},
                      f"{protocol.name} protocol, seed 0")
    cpu = cpu_seconds([t for ts in timings.values() for t in ts])
    body = "\n".join([
        "## Accuracy: E-PoseNet against classical baselines (`bench/train_synthetic.py`)", "",
        f"Machine: {machine()}  ", f"Command: `{command_line()}`  ",
        f"Protocol: {protocol.about}. Seeds {seeds}; {len(train_set)} frames in the training split, {len(test)} "
        f"test frames ({protocol.spec.width}x{protocol.spec.height}); trainer settings "
        f"`{' '.join(protocol.settings)}`. Total training CPU time {cpu:.0f} s; wall time "
        f"{time.perf_counter() - start:.0f} s.", "",
        "Cells: mean +/- std over seeds of each run's median error on the test frames.", "", table, "",
        "Differences (first minus second; negative: the first has the lower error) with 95% intervals, the wider "
        "of a bootstrap over seeds and test frames and Welch's t over per-seed medians; 'held' when the "
        "interval lies below zero, 'contradicted' above, 'inconclusive' across:", "",
        *findings, "", "![validation curves](validation_curves.png)"])
    print(table)
    print("\n".join(findings))
    write_section("train_synthetic", body)
    means = {n: [mean_std(errors[n][0])[0], mean_std(errors[n][1])[0]] for n in chosen}
    save_json("train_synthetic", {"protocol": protocol.name, "seeds": seeds, "cpu_s": cpu, "intervals": figures,
                                  "labels": {n: m.label for n, m in chosen.items()}, "timings": timings,
                                  "means": means, "baselines": baselines})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
