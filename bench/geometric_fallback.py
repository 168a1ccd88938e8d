"""Benchmark: the geometric pose where local features have little to hold on to, the built-in room (faces
painted with procedural discs, bars and gradients, 128x96 frames): how often it falls back, and whether the
published pose is ever worse than today's refined pose there.

The default model of ``bench/retrieval.py`` (its runs are shared under ``bench/runs/<protocol>``) is trained
per seed; its map is built as ``eposenet-export --map`` builds it (no depth: points triangulated between
mapping frames of known pose; the scene's own intrinsics), calibrated on the validation frames, and every
test frame is localized as the node localizes it, at the training roll (+/-10 deg) and rolled anywhere
(+/-180 deg). Beside it the refined pose, the regression, the 16x12 lookup and the hloc-like baseline of
``bench/geometric.py``; the fallback reasons per frame; differences with 95% intervals paired by seed.
"""
from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_seconds, save_json, seed_runs, start_sweep  # noqa: E402
from geometric import answer_table, baseline_answers, seed_answers  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402
from retrieval import models  # noqa: E402

from eposenet_core.data.datasets.synthetic import SyntheticDataset  # noqa: E402
from eposenet_core.runtime.intrinsics import CameraIntrinsics  # noqa: E402

MODEL = "n8_eq"  # the trainer's default model in bench/retrieval.py


def main() -> int:
    args, out, protocol, start = start_sweep(__doc__)
    model = models(protocol.width)[MODEL]
    seeds = list(range(args.seeds))
    timings = seed_runs(out, model.key, protocol, model.options, seeds, args.resume)
    tests = {f"roll +/-{deg:.0f} deg": SyntheticDataset(replace(protocol.spec, test_roll_deg=deg), "test")
             for deg in (protocol.spec.test_roll_deg, 180.0)}
    k = protocol.spec.intrinsics
    intrinsics = CameraIntrinsics(k.width, k.height, k.fx, k.fy, k.cx, k.cy)
    per_seed, fallbacks, maps = [], [], []
    for seed in seeds:
        errors, fell, refiner, splits, built = seed_answers(out / f"{model.key}_s{seed}", tests, intrinsics)
        per_seed.append(errors)
        fallbacks.append(fell)
        maps.append(built)
        if seed == 0:
            baselines = {name: baseline_answers(refiner, splits, test) for name, test in tests.items()}
    _, lines, findings, figures = answer_table(per_seed, baselines, fallbacks, "test roll")
    reasons = {name: {reason: float(np.mean([f[name].get(reason, 0.0) for f in fallbacks]))
                      for reason in sorted({r for f in fallbacks for r in f[name]})} for name in tests}
    body = "\n".join([
        "## Geometric pose where features are scarce: the built-in room (`bench/geometric_fallback.py`)", "",
        f"Machine: {machine()}  ", f"Command: `{command_line()}`  ",
        f"The default model ({MODEL}) under the {protocol.about}; seeds {seeds}; "
        f"{len(next(iter(tests.values())))} test frames of {k.width}x{k.height} per roll range. Maps: "
        f"{np.mean([m['keyframes'] for m in maps]):.0f} keyframes, {np.mean([m['points'] for m in maps]):.0f} "
        f"triangulated points (mean over seeds). Wall time {time.perf_counter() - start:.0f} s, training CPU "
        f"time {cpu_seconds(timings):.0f} s.", "",
        "Cells: median position / orientation error, mean over seeds (fraction within 5 cm and 5 deg, fraction "
        "within 0.25 m and 2 deg); the hloc-like baseline and the 16x12 lookup do not depend on the seed.", "",
        *lines, "", "Why frames fell back (share of the test frames, mean over seeds): "
        + "; ".join(f"{name}: " + ", ".join(f"{r} {v:.2f}" for r, v in found.items())
                    for name, found in reasons.items()), "",
        "Differences (first minus second; negative: the geometric pose errs less), 95% intervals paired by seed; "
        "the target is that none of the published pose's against the refined pose is contradicted:", "",
        *findings])
    print(body)
    write_section("geometric_fallback", body)
    save_json("geometric_fallback", {"seeds": seeds, "intervals": figures, "fallback_reasons": reasons,
                                     "maps": maps})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
