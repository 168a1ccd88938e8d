"""Benchmark: model size and speed. Trainable (escnn) and exported dense parameters; batch-1 CPU
forward latency at 225 px of the exported N=8 model with the trainer's default kernels (e2wrn's 5x5) and
with 3x3 kernels, the escnn N=8 model in eval mode and the exported N=1 model, as ratios measured in one
interleaved run; the default exported N=8 model under onnxruntime, TorchScript and eager torch at the same
thread count, idle and beside a CPU-bound neighbour process; training images/s of N=8 vs N=1 (3x3 kernels,
the paper's comparison)."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import save_json  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402
from runtimes import cpu_neighbour, runtime_callables  # noqa: E402

from eposenet_core.training.loss import LearnedWeightsLoss  # noqa: E402
from eposenet_core.models.epose_net import EPoseNet, ModelConfig, parameter_report  # noqa: E402
from eposenet_core.training.trainer import default_kernels  # noqa: E402

DEFAULT_N8 = "exported N=8, e2wrn 5x5 kernels (the default)"


def latency_ms(models, size: int, repeats: int, numpy_input: bool = False):
    """Median batch-1 forward time of each model, measured round-robin so drift hits all alike."""
    x = torch.rand(1, 3, size, size)
    x = x.numpy() if numpy_input else x
    times = {name: [] for name in models}
    with torch.no_grad():
        for model in models.values():
            for _ in range(3):
                model(x)
        for _ in range(repeats):
            for name, model in models.items():
                start = time.perf_counter()
                model(x)
                times[name].append(time.perf_counter() - start)
    return {name: 1e3 * float(np.median(t)) for name, t in times.items()}


def runtime_table(dense, size: int, repeats: int, threads: int):
    """Rows and figures: each runtime's forward ms, idle and beside a CPU-bound neighbour."""
    calls = runtime_callables(dense, size, threads)
    idle = latency_ms(calls, size, repeats, numpy_input=True)
    with cpu_neighbour():
        time.sleep(1.0)
        loaded = latency_ms(calls, size, repeats, numpy_input=True)
    rows = [f"| runtime (exported N=8, batch 1, {size} px, {threads} threads) | idle ms | / TorchScript | "
            "with a CPU-bound neighbour ms | / TorchScript |", "|---|---|---|---|---|"]
    rows += [f"| {name} | {idle[name]:.1f} | {idle[name] / idle['TorchScript']:.2f} | {loaded[name]:.1f} | "
             f"{loaded[name] / loaded['TorchScript']:.2f} |" for name in calls]
    ort_idle = idle["onnxruntime"] / idle["TorchScript"]
    ort_loaded = loaded["onnxruntime"] / loaded["TorchScript"]
    rows += ["", f"- onnxruntime / TorchScript idle {ort_idle:.2f} (target <= 0.7: "
             f"{'met' if ort_idle <= 0.7 else 'NOT met'}), beside a CPU-bound neighbour {ort_loaded:.2f} "
             f"(target <= 0.5: {'met' if ort_loaded <= 0.5 else 'NOT met'})."]
    return rows, {"idle_ms": idle, "loaded_ms": loaded}


def training_rate(group_order: int, width: float, size: int, batch: int, steps: int) -> float:
    torch.manual_seed(0)
    model = EPoseNet(ModelConfig(group_order=group_order, width=width)).train()
    loss_fn = LearnedWeightsLoss()
    optimizer = torch.optim.Adam([*model.parameters(), *loss_fn.parameters()], lr=1e-4, eps=1e-5)
    x, t, q = torch.rand(batch, 3, size, size), torch.rand(batch, 3), torch.tensor([[1.0, 0, 0, 0]] * batch)
    durations = []
    for step in range(steps + 1):
        start = time.perf_counter()
        loss, _, _ = loss_fn(*model(x), t, q)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if step:  # the first step pays one-off set-up
            durations.append(time.perf_counter() - start)
    return batch / float(np.median(durations))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", type=int, default=225)
    parser.add_argument("--threads", type=int, default=2, help="CPU threads of every runtime")
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--train-steps", type=int, default=4)
    parser.add_argument("--train-batch", type=int, default=8)
    args = parser.parse_args()
    start = time.perf_counter()
    torch.set_num_threads(args.threads)
    # the paper's claims compare N=8 and N=1 at one kernel size (3x3); the trainer's default N=8 has e2wrn's 5x5
    reports = {n: parameter_report(ModelConfig(group_order=n)) for n in (8, 1)}
    default_kernels_report = parameter_report(ModelConfig(group_order=8, kernels=default_kernels(8)))
    torch.manual_seed(0)
    c8, n1 = EPoseNet(ModelConfig(group_order=8)).eval(), EPoseNet(ModelConfig(group_order=1)).eval()
    default8 = EPoseNet(ModelConfig(group_order=8, kernels=default_kernels(8))).eval()
    models = {DEFAULT_N8: default8.export(), "exported N=8, 3x3 kernels": c8.export(),
              "escnn N=8 (eval mode), 3x3 kernels": c8, "exported N=1": n1.export()}
    lat = latency_ms(models, args.size, args.repeats)
    runtime_rows, runtime_figures = runtime_table(models[DEFAULT_N8], args.size, args.repeats, args.threads)
    rates = {(n, w, s): training_rate(n, w, s, args.train_batch if s == args.size else 32, args.train_steps)
             for n in (8, 1) for (w, s) in ((1.0, args.size), (0.5, 65))}
    params = ["| | N=8, 3x3 kernels | N=1 | N=8 / N=1 | N=8, e2wrn 5x5 kernels (default) |", "|---|---|---|---|---|"]
    for key, label in (("backbone_trainable", "backbone, trainable (escnn)"),
                       ("backbone_exported", "backbone, exported dense"),
                       ("model_trainable", "whole model, trainable"), ("model_exported", "whole model, exported")):
        a, b = getattr(reports[8], key), getattr(reports[1], key)
        params.append(f"| {label} | {a:,} | {b:,} | {a / b:.3f} | {getattr(default_kernels_report, key):,} |")
    base = lat["exported N=1"]
    speed = ["| model (batch 1, %d px) | forward ms | / exported N=1 |" % args.size, "|---|---|---|"]
    speed += [f"| {name} | {ms:.1f} | {ms / base:.2f} |" for name, ms in lat.items()]
    train_rows = ["| training setting | N=8 images/s | N=1 images/s | N=8 / N=1 |", "|---|---|---|---|"]
    for w, s in ((1.0, args.size), (0.5, 65)):
        a, b = rates[(8, w, s)], rates[(1, w, s)]
        train_rows.append(f"| width {w:g}, {s} px | {a:.1f} | {b:.1f} | {a / b:.2f} |")
    body = "\n".join(["## Size and speed (`bench/size_speed.py`)", "", f"Machine: {machine()}  ",
                      f"Command: `{command_line()}`  ", f"Width 1.0 models, untrained; wall time "
                      f"{time.perf_counter() - start:.0f} s.", "", *params, "", *speed, "", *runtime_rows, "",
                      *train_rows])
    print(body)
    write_section("size_speed", body)
    save_json("size_speed", {"params": {**{str(n): vars(r) for n, r in reports.items()},
                                        "8_default_kernels": vars(default_kernels_report)}, "latency_ms": lat,
                             "runtimes": runtime_figures,
                             "train_images_per_s": {f"n{n}_w{w}_s{s}": r for (n, w, s), r in rates.items()}})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
