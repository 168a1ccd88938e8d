"""Benchmark: what a new user gets from the trainer's defaults, on a scene no setting was tuned to.

Each model is trained once per seed with the trainer's defaults and only what
2 CPU cores force (68 px images, 65 px crops, width 0.25, 300 frames of
synthetic scene 11, which no benchmark or default was chosen on); last.ckpt,
what ``eposenet-export RUN`` exports, is tested. The default E-PoseNet (N=8,
equivariant head) and the paper's MLP head on the same backbone run under the
default length and under the 30 epochs that were the default before it, so the
table shows both what the default length buys and what each head learns in a
short run; both heads at the default length also answer retrieval-refined (appearance
keys, as ``eposenet-export --retrieval`` builds them), and so does the default model with 3x3 kernels
(the default before e2wrn's 5x5), beside it. Prints and writes the table
beside the lookup baselines, seed-paired differences, and both heads'
validation curves against optimiser steps (bench/default_recipe_curves.png).
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Dict, List, NamedTuple, Tuple

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_seconds, save_json, seed_errors, seed_runs, start_sweep  # noqa: E402
from retrieval import refined_errors  # noqa: E402
from models import Model  # noqa: E402
from results_md import write_section  # noqa: E402
from roll_split import roll_section  # noqa: E402
from seed_tables import compare, compare_pairs, seed_table, sweep_section  # noqa: E402
from stats import mean_std  # noqa: E402

from eposenet_core.data.datasets.synthetic import SyntheticDataset  # noqa: E402
from eposenet_core.runtime.checkpoint import load_checkpoint  # noqa: E402
from eposenet_core.evaluation.baselines import baseline_rows, nearest_neighbour_errors  # noqa: E402

BENCH = Path(__file__).resolve().parent
SHORT = ("--epochs", "30")  # the default length before this benchmark
# also answered retrieval-refined, as eposenet-export --retrieval builds it
REFINED_VARIANTS = ("default", "mlp", "default_3x3")


class Variant(NamedTuple):
    """A model and the trainer options beyond its own, with its run-folder key and its label."""

    model: Model
    extra: Tuple[str, ...]
    key: str
    label: str


def variants(width: float) -> Dict[str, Variant]:
    equivariant, mlp = Model(8, "equivariant", width), Model(8, "mlp", width)
    previous = Model(8, "equivariant", width, kernels="resnet")
    return {
        "default": Variant(equivariant, (), equivariant.key, f"{equivariant.label}, default length"),
        "mlp": Variant(mlp, (), mlp.key, f"{mlp.label}, default length"),
        "default_30": Variant(equivariant, SHORT, f"{equivariant.key}_e30", f"{equivariant.label}, 30 epochs"),
        "mlp_30": Variant(mlp, SHORT, f"{mlp.key}_e30", f"{mlp.label}, 30 epochs"),
        "default_3x3": Variant(previous, (), previous.key, f"{previous.label}, default length"),
    }


def steps_per_epoch(run: Path) -> float:
    """Optimiser steps per epoch of a finished run, from Adam's step count in its last checkpoint."""
    last = load_checkpoint(run / "last.ckpt")
    return float(next(iter(last["optimizer"]["state"].values()))["step"]) / last["epoch"]


def curves(path: Path, runs: Dict[str, List[Path]], title: str) -> None:
    """Validation median orientation and position error of each variant (mean over seeds) against the
    optimiser steps taken, so runs of any length and batch compare at equal training."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10.0, 3.8), dpi=100)
    for name, folders in runs.items():
        logs = [json.loads((run / "log.json").read_text()) for run in folders]
        epochs = [row["epoch"] for row in logs[0]]
        for ax, column in zip(axes, ("val_median_orientation_deg", "val_median_position_m")):
            values = np.mean([[row[column] for row in log[:len(epochs)]] for log in logs], axis=0)
            ax.plot(np.array(epochs) * steps_per_epoch(folders[0]), values, label=name, linewidth=1)
    for ax, ylabel in zip(axes, ("validation median orientation [deg]", "validation median position [m]")):
        ax.set_xlabel("optimiser steps")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main() -> int:
    args, out, protocol, start = start_sweep(__doc__, default_protocol="new_user")
    seeds = list(range(args.seeds))
    chosen = variants(protocol.width)
    timings = {name: [] for name in chosen}
    for seed in seeds:  # seed-major: an interrupted sweep resumes with every variant at the same seeds
        for name, variant in chosen.items():
            timings[name] += seed_runs(out, variant.key, protocol, [*variant.model.options, *variant.extra],
                                       [seed], args.resume)
    train_set, test = SyntheticDataset(protocol.spec, "train"), SyntheticDataset(protocol.spec, "test")
    errors = {name: seed_errors(out, variant.key, protocol, seeds, test) for name, variant in chosen.items()}
    labels = {n: v.label for n, v in chosen.items()}
    for name in REFINED_VARIANTS:  # the pose a file exported with --retrieval answers
        errors[f"{name}_refined"] = refined_errors(out, chosen[name].key, seeds, test, protocol.checkpoint)
        labels[f"{name}_refined"] = f"{chosen[name].label}, retrieval-refined"
        timings[f"{name}_refined"] = timings[name]
    baselines = dict(baseline_rows(train_set, test))
    table = seed_table([(labels[n], errors[n], timings[n]) for n in errors], baselines)
    findings, figures = compare_pairs((("default", "mlp"), ("default", "default_30"), ("mlp", "mlp_30"),
                                       ("default_30", "mlp_30"), ("default_refined", "default"),
                                       ("default_refined", "mlp_refined"), ("default_refined", "mlp"),
                                       ("default", "default_3x3"), ("default_refined", "default_3x3_refined")),
                                      labels, errors)
    thumb = nearest_neighbour_errors(train_set, test)
    thumbs = np.tile(thumb.position_m, (len(seeds), 1)), np.tile(thumb.orientation_deg, (len(seeds), 1))
    for name in ("default", *[f"{n}_refined" for n in REFINED_VARIANTS]):
        line, figures[f"{name}_minus_thumbnail"] = compare(f"{labels[name]} minus the 16x12 thumbnail lookup",
                                                           errors[name], thumbs, paired_seeds=True)
        findings.append(line)
    spread = {n: [mean_std(errors[n][0])[1], mean_std(errors[n][1])[1]] for n in errors}
    curves(BENCH / "default_recipe_curves.png", {v.label: [out / f"{v.key}_s{seed}" for seed in seeds]
                                                 for v in chosen.values()},
           f"{protocol.name} protocol, mean of {len(seeds)} seeds")
    cpu = cpu_seconds([t for name in chosen for t in timings[name]])
    body = sweep_section(
        "## The trainer's defaults on an untuned scene (`bench/default_recipe.py`)",
        f"Protocol: {protocol.about}. Seeds {seeds}; {len(train_set)} frames in the training split, {len(test)} "
        f"test frames. Total training CPU time {cpu:.0f} s; wall time {time.perf_counter() - start:.0f} s.",
        table, findings, "default_recipe_curves.png")
    split = roll_section(out, {v.label: v.key for v in chosen.values()}, seeds, protocol.checkpoint, test)
    body += "\n\n" + split
    print(table)
    print("\n".join(findings))
    print(split)
    write_section("default_recipe", body)
    means = {n: [mean_std(errors[n][0])[0], mean_std(errors[n][1])[0]] for n in errors}
    save_json("default_recipe", {"protocol": protocol.name, "seeds": seeds, "cpu_s": cpu, "intervals": figures,
                                 "labels": {**labels, "thumbnail": "the 16x12 thumbnail lookup"}, "timings": timings,
                                 "means": means,
                                 "seed_sd": spread, "baselines": baselines})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
