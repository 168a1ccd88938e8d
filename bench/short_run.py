"""Benchmark: what each head learns in a 40-epoch run at the sizes of issue 19's new-user trial.

Both heads of E-PoseNet N=8, the default equivariant head and the paper's mlp head, each with the default
kernels (escnn's e2wrn choice, 5x5) and with ResNet18's 3x3 (``--kernels resnet``), train 40 epochs with
the trainer's defaults and only the sizes that trial used on 2 CPU cores (128 px images, 97 px crops,
width 0.5; 300 frames of synthetic scene 11, which no default was tuned on); last.ckpt, what
``eposenet-export RUN`` exports, is tested; both heads with the default kernels also answer
retrieval-refined, as ``eposenet-export --retrieval`` builds it. Prints and writes the table beside the lookup
baselines, the seed-paired differences, and every model's validation curves against optimiser steps
(bench/short_run_curves.png). bench/default_recipe.py runs the same comparison at 68 px and width 0.25.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_seconds, save_json, seed_errors, seed_runs, start_sweep  # noqa: E402
from default_recipe import curves  # noqa: E402
from retrieval import refined_errors  # noqa: E402
from models import Model  # noqa: E402
from results_md import write_section  # noqa: E402
from roll_split import roll_section  # noqa: E402
from seed_tables import compare, compare_pairs, seed_table, sweep_section  # noqa: E402
from stats import mean_std  # noqa: E402

from eposenet_core.data.datasets.synthetic import SyntheticDataset  # noqa: E402
from eposenet_core.evaluation.baselines import baseline_rows, nearest_neighbour_errors  # noqa: E402

BENCH = Path(__file__).resolve().parent
EPOCHS = 40  # the length of the trial
REFINED_VARIANTS = ("default", "mlp")  # also answered retrieval-refined, as eposenet-export --retrieval builds it


def main() -> int:
    args, out, protocol, start = start_sweep(__doc__, default_protocol="new_user_wide")
    seeds = list(range(args.seeds))
    length = ("--epochs", str(EPOCHS))
    models = {"default": Model(8, "equivariant", protocol.width, extra=length, tag=f"e{EPOCHS}"),
              "mlp": Model(8, "mlp", protocol.width, extra=length, tag=f"e{EPOCHS}"),
              "3x3": Model(8, "equivariant", protocol.width, kernels="resnet", extra=length, tag=f"e{EPOCHS}"),
              "mlp_3x3": Model(8, "mlp", protocol.width, kernels="resnet", extra=length, tag=f"e{EPOCHS}")}
    timings = {name: [] for name in models}
    for seed in seeds:  # seed-major: an interrupted sweep resumes with every model at the same seeds
        for name, model in models.items():
            timings[name] += seed_runs(out, model.key, protocol, model.options, [seed], args.resume)
    train_set, test = SyntheticDataset(protocol.spec, "train"), SyntheticDataset(protocol.spec, "test")
    errors = {name: seed_errors(out, model.key, protocol, seeds, test) for name, model in models.items()}
    labels = {name: model.label for name, model in models.items()}
    for name in REFINED_VARIANTS:
        errors[f"{name}_refined"] = refined_errors(out, models[name].key, seeds, test, protocol.checkpoint)
        labels[f"{name}_refined"] = f"{labels[name]}, retrieval-refined"
        timings[f"{name}_refined"] = timings[name]
    baselines = dict(baseline_rows(train_set, test))
    table = seed_table([(labels[n], errors[n], timings[n]) for n in errors], baselines)
    findings, figures = compare_pairs((("default", "mlp"), ("default", "mlp_3x3"), ("default", "3x3"),
                                       ("3x3", "mlp_3x3"), ("default_refined", "mlp_refined"),
                                       ("default_refined", "mlp")), labels, errors)
    thumb = nearest_neighbour_errors(train_set, test)
    thumbs = np.tile(thumb.position_m, (len(seeds), 1)), np.tile(thumb.orientation_deg, (len(seeds), 1))
    for name in errors:
        line, figures[f"{name}_minus_thumbnail"] = compare(f"{labels[name]} minus the 16x12 thumbnail lookup",
                                                           errors[name], thumbs, paired_seeds=True)
        findings.append(line)
    curves(BENCH / "short_run_curves.png", {labels[n]: [out / f"{m.key}_s{seed}" for seed in seeds]
                                            for n, m in models.items()},
           f"{protocol.name} protocol, {EPOCHS} epochs, mean of {len(seeds)} seeds")
    cpu = cpu_seconds([t for name in models for t in timings[name]])
    body = sweep_section(
        "## Both heads in a 40-epoch run (`bench/short_run.py`)",
        f"Protocol: {protocol.about}; {EPOCHS} epochs. Seeds {seeds}; {len(train_set)} frames in the training "
        f"split, {len(test)} test frames. Total training CPU time {cpu:.0f} s; wall time "
        f"{time.perf_counter() - start:.0f} s.", table, findings, "short_run_curves.png")
    split = roll_section(out, {m.label: m.key for m in models.values()}, seeds, protocol.checkpoint, test)
    body += "\n\n" + split
    print(table)
    print("\n".join(findings))
    print(split)
    write_section("short_run", body)
    save_json("short_run", {"protocol": protocol.name, "seeds": seeds, "cpu_s": cpu, "intervals": figures,
                            "labels": {**labels, "thumbnail": "the 16x12 thumbnail lookup"}, "timings": timings,
                            "means": {n: [mean_std(errors[n][0])[0], mean_std(errors[n][1])[0]] for n in errors},
                            "baselines": baselines})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
