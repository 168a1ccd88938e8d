"""Benchmark: data efficiency. E-PoseNet N=8 (the roll-equivariant head and the paper's MLP head), escnn's
N=1 basis and torchvision's ResNet18 train on
10, 25, 50 and 100% of the training frames (evenly spaced through the trajectories), once per seed,
each under the protocol's stopping rule (the converged protocol: to its validation plateau) with the
same number of optimiser steps and of validations (epochs, patience and the validation period scaled by
1/fraction). Errors
against the fraction go to bench/data_efficiency.png; each fraction's N=8 minus baseline carries a
95% interval (bench/stats.py: the wider of the bootstrap and Welch's t)."""
from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_seconds, plot_lines, save_json, seed_errors, seed_runs, start_sweep  # noqa: E402
from models import Model  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402
from seed_tables import compare, seed_table  # noqa: E402
from stats import mean_std  # noqa: E402

from eposenet_core.evaluation.baselines import baseline_rows  # noqa: E402
from eposenet_core.data.datasets.synthetic import SyntheticDataset  # noqa: E402

FRACTIONS = (0.1, 0.25, 0.5, 1.0)
VARIANTS = ("N=8 equivariant", "N=8 mlp")  # E-PoseNet, each compared with each baseline
BASELINES = ("N=1", "ResNet18")
BENCH = Path(__file__).resolve().parent


def fraction_options(protocol, fraction: float) -> list:
    """Trainer options of a fraction: fewer frames, and epochs, plateau patience and the validation period
    scaled by 1/fraction, so every run gets the same number of optimiser steps, validates after the same
    steps, and stops after the same number of steps without improvement (with the full run's epochs, 10% of
    the frames would be 10x fewer steps; validating each one-step epoch would cost more than training)."""
    if fraction == 1.0:
        return []
    settings = list(protocol.settings)
    scaled = ["--validate-every", str(int(round(1 / fraction)))]
    for flag in ("--epochs", "--plateau-patience"):
        if flag in settings:
            scaled += [flag, str(int(round(int(settings[settings.index(flag) + 1]) / fraction)))]
    return ["--train-fraction", f"{fraction:g}", *scaled]


def run_key(model: Model, fraction: float) -> str:
    """The full-data run is the accuracy benchmark's run of the same model (shared with --resume)."""
    return model.key if fraction == 1.0 else f"{model.key}_f{int(round(fraction * 100))}"


def main() -> int:
    args, out, protocol, start = start_sweep(__doc__)
    seeds = list(range(args.seeds))
    w = protocol.width
    # N=8 with 3x3 kernels, as this sweep was run before e2wrn's 5x5 kernels became the default
    models = {"N=8 equivariant": Model(8, "equivariant", w, kernels="resnet"),
              "N=8 mlp": Model(8, "mlp", w, kernels="resnet"),
              "N=1": Model(1, "mlp", w), "ResNet18": Model(1, "mlp", w, backbone="resnet18")}
    runs = {(name, f): run_key(m, f) for name, m in models.items() for f in FRACTIONS}
    timings = {key: [] for key in runs.values()}
    for seed in seeds:  # seed-major: an interrupted sweep has every run at the same seeds
        for (name, f), key in runs.items():
            options = [*models[name].options, *fraction_options(protocol, f)]
            timings[key] += seed_runs(out, key, protocol, options, [seed], args.resume)
    train_set, test = SyntheticDataset(protocol.spec, "train"), SyntheticDataset(protocol.spec, "test")
    errors = {key: seed_errors(out, key, protocol, seeds, test) for key in runs.values()}
    rows = [(f"{name}, {int(f * 100)}% of frames", errors[key], timings[key]) for (name, f), key in runs.items()]
    table = seed_table(rows, dict(baseline_rows(train_set, test)))
    findings, figures = [], {}
    for variant in VARIANTS:
        for baseline in BASELINES:
            for f in FRACTIONS:
                line, figures[f"{variant} minus {baseline}, {int(f * 100)}%"] = compare(
                    f"{int(f * 100)}% of the frames, {variant} minus {baseline}", errors[runs[(variant, f)]],
                    errors[runs[(baseline, f)]])
                findings.append(line)
    plot_lines(BENCH / "data_efficiency.png", [100 * f for f in FRACTIONS],
               {name: [mean_std(errors[runs[(name, f)]][0])[0] for f in FRACTIONS] for name in models},
               "training frames used [%]", "median position error [m], mean of seeds",
               f"data efficiency ({protocol.name} protocol, {len(seeds)} seeds)", logx=True)
    cpu = cpu_seconds([t for ts in timings.values() for t in ts])
    body = "\n".join([
        "## Data efficiency (`bench/data_efficiency.py`)", "", f"Machine: {machine()}  ",
        f"Command: `{command_line()}`  ",
        f"Protocol: {protocol.about}. Seeds {seeds}; fractions of the {len(train_set)}-frame training split "
        f"(validation frames held out first, the same for every fraction), {len(test)} test frames; models "
        f"{', '.join(m.label for m in models.values())}. Total training CPU time {cpu:.0f} s (the 100% runs are "
        f"shared with bench/train_synthetic.py); wall time {time.perf_counter() - start:.0f} s.", "",
        table, "", "Differences: each N=8 model minus the baseline at the same fraction (negative: N=8 better).",
        "",
        *findings, "", "![data efficiency](data_efficiency.png)"])
    print(body)
    write_section("data_efficiency", body)
    save_json("data_efficiency", {"protocol": protocol.name, "seeds": seeds, "cpu_s": cpu, "intervals": figures,
                                  "medians": {f"{name}_{int(f * 100)}": mean_std(errors[key][0])[0]
                                              for (name, f), key in runs.items()}})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
