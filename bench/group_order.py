"""Benchmark: the group-order sweep (the paper's T-LESS figure) on the synthetic scene.

N in {1, 2, 4, 8, 16}, each trained once per seed under one protocol, twice:
with the trainable parameters fixed (width times sqrt(N) from half the
protocol's width, the paper's protocol) and with the channels fixed (the
protocol's width for every N, so the parameters shrink about N-fold). Every
N >= 2 uses the roll-equivariant head. Mean +/- std over seeds, each N's 95%
bootstrap interval against N=1 of its sweep, and bench/group_order.png.
Continuous SO(2) (escnn's Fourier non-linearities) is not in the sweep: it
needs a different backbone (irrep fields) that this project does not build.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_seconds, plot_lines, save_json, seed_errors, seed_runs, start_sweep  # noqa: E402
from models import Model, parameter_matched  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402
from seed_tables import compare, seed_table  # noqa: E402
from stats import mean_std  # noqa: E402

from eposenet_core.evaluation.baselines import baseline_rows  # noqa: E402
from eposenet_core.data.datasets.synthetic import SyntheticDataset  # noqa: E402
from eposenet_core.models.epose_net import EPoseNet, ModelConfig, count_parameters  # noqa: E402

ORDERS = (1, 2, 4, 8, 16)
BENCH = Path(__file__).resolve().parent


def sweeps(width: float):
    """(sweep name, {N: model}): parameters fixed from width/2 (so N=4 is the channel sweep's N=4), and
    channels fixed at ``width``."""
    head = {n: "equivariant" if n > 1 else "mlp" for n in ORDERS}
    # 3x3 kernels at every N: the sweep compares groups, not kernel sizes (e2wrn's 5x5 is the default for N > 4)
    return {"parameters fixed": {n: parameter_matched(n, width / 2, kernels="resnet") for n in ORDERS},
            "channels fixed": {n: Model(n, head[n], width, kernels="resnet") for n in ORDERS}}


def trainable(model: Model) -> int:
    config = ModelConfig(group_order=model.group_order, width=model.width, head=model.head, kernels=model.kernels)
    return count_parameters(EPoseNet(config).backbone)


def main() -> int:
    args, out, protocol, start = start_sweep(__doc__)
    seeds = list(range(args.seeds))
    chosen = sweeps(protocol.width)
    distinct = {m.key: m for models in chosen.values() for m in models.values()}
    timings = {key: [] for key in distinct}
    for seed in seeds:  # seed-major: an interrupted sweep has every model at the same seeds
        for key, model in distinct.items():
            timings[key] += seed_runs(out, key, protocol, model.options, [seed], args.resume)
    train_set, test = SyntheticDataset(protocol.spec, "train"), SyntheticDataset(protocol.spec, "test")
    errors = {key: seed_errors(out, key, protocol, seeds, test) for key in distinct}
    baselines = dict(baseline_rows(train_set, test))
    sections, figures, series = [], {}, {}
    for sweep, models in chosen.items():
        rows = [(f"N={n} ({m.label}; {trainable(m):,} backbone parameters)", errors[m.key], timings[m.key])
                for n, m in models.items()]
        findings = []
        for n in ORDERS[1:]:
            line, figures[f"{sweep}: N={n} minus N=1"] = compare(f"N={n} minus N=1", errors[models[n].key],
                                                                 errors[models[1].key])
            findings.append(line)
        sections += [f"### {sweep.capitalize()}", "", seed_table(rows, baselines if sweep == "channels fixed" else {}),
                     "", *findings, ""]
        series[f"{sweep}: position [m]"] = [mean_std(errors[m.key][0])[0] for m in models.values()]
        series[f"{sweep}: orientation [deg] / 10"] = [mean_std(errors[m.key][1])[0] / 10 for m in models.values()]
    plot_lines(BENCH / "group_order.png", list(ORDERS), series, "group order N", "mean over seeds of median error",
               f"group order sweep ({protocol.name} protocol, {len(seeds)} seeds)", logx=True)
    cpu = cpu_seconds([t for ts in timings.values() for t in ts])
    body = "\n".join([
        "## Group order sweep (`bench/group_order.py`)", "", f"Machine: {machine()}  ",
        f"Command: `{command_line()}`  ",
        f"Protocol: {protocol.about}. Seeds {seeds}; {len(train_set)} frames in the training split, {len(test)} test "
        f"frames; trainer settings `{' '.join(protocol.settings)}`. Total training CPU time {cpu:.0f} s (runs shared "
        f"with other benchmarks of the protocol count here too); wall time {time.perf_counter() - start:.0f} s. "
        "Continuous SO(2) was not run (not built by this project).", "",
        "Differences are each N minus N=1 of the same sweep, with 95% intervals (the wider of a bootstrap over "
        "seeds and test frames and Welch's t over per-seed medians).", "",
        *sections, "![group order](group_order.png)"])
    print(body)
    write_section("group_order", body)
    medians = {f"{sweep}: N={n}": [mean_std(errors[m.key][0])[0], mean_std(errors[m.key][1])[0]]
               for sweep, models in chosen.items() for n, m in models.items()}
    save_json("group_order", {"protocol": protocol.name, "seeds": seeds, "cpu_s": cpu, "intervals": figures,
                              "medians": medians})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
