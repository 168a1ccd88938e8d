"""Benchmark: is the per-frame covariance of ``--uncertainty`` calibrated and informative?

E-PoseNet N=8 trains with ``--uncertainty`` once per seed (the accuracy
protocol's settings); its calibration factors come from the held-out
validation frames. On the synthetic test frames and on the test frames of a
scene it never saw (another scene seed), it measures: the fraction of frames
whose position (and orientation) error lies inside the 1-, 2- and 3-sigma
balls against the nominal 3-D Gaussian values; the mean negative
log-likelihood against the best constant covariance fitted on the same
validation frames; the median error of the 50% most confident frames against
all frames; and the AUROC with which sigma tells the unseen scene's frames
from the test frames. Each figure is given for both calibrations of the same
trained model: the split-conformal factors the checkpoint carries (the
default, fitted at 95%) and maximum-likelihood factors refitted on the same
validation frames (``--calibration ml``); their 95%-ball coverage is the level
a Mahalanobis gate uses. Under each named shift of the test frames
(eposenet_core/data/scene_shifts.py: lighting, occluders, motion blur) and
on the unseen scene it reports how much the error grows, how coverage at the
95% ball holds, and the AUROC with which sigma tells the shifted frames from
the clean ones.
"""
from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_seconds, predict, save_json, seed_runs, start_sweep  # noqa: E402
from eposenet_core.runtime.checkpoint import load_checkpoint  # noqa: E402
from models import Model  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402

from eposenet_core.data.datasets.base import held_out_split  # noqa: E402
from eposenet_core.data.datasets.synthetic import SyntheticDataset  # noqa: E402
from eposenet_core.data.scene_shifts import SHIFTS, ShiftedDataset  # noqa: E402
from eposenet_core.evaluation.metrics import PoseErrors  # noqa: E402
from eposenet_core.training.trainer import VALIDATION_FRACTION  # noqa: E402
from eposenet_core.runtime.uncertainty import (CHI3_COVERAGE, DEFAULT_LEVEL, auroc, chi3_radius,  # noqa: E402
                                              coverage, fit_factor, gaussian_nll)

UNSEEN_SCENE_SEED = 7
AXES = (("position", 0, "m"), ("orientation", 1, "rad"))


def options(parser) -> None:
    parser.add_argument("--unseen-scene-seed", type=int, default=UNSEEN_SCENE_SEED,
                        help="scene seed of the scene the model never trained on")


def frame_figures(run: Path, checkpoint: str, dataset) -> dict:
    """Per-frame errors (position m, orientation rad), calibrated sigmas and the raw scales behind them (sigma
    over the checkpoint's factors) of a run on ``dataset``."""
    prediction = predict(run, dataset, checkpoint)
    errors = PoseErrors.between(prediction.position, prediction.quaternion, dataset.positions, dataset.quaternions)
    calibration = load_checkpoint(run / checkpoint)["uncertainty_calibration"]
    factors = np.array([calibration["position"], calibration["orientation"]])
    return {"errors": np.stack([errors.position_m, np.radians(errors.orientation_deg)], axis=1),
            "sigma": prediction.sigma, "raw": prediction.sigma / factors}


def shift_figures(test: dict, shifted: dict, name: str) -> dict:
    """How the error, the 95%-ball coverage and sigma's separation change from the clean test frames to
    ``shifted`` (position and orientation)."""
    radius = chi3_radius(DEFAULT_LEVEL)
    out = {}
    for axis_name, axis, _ in AXES:
        e, s = shifted["errors"][:, axis], shifted["sigma"][:, axis]
        out[f"{name}_{axis_name}_error_ratio"] = float(np.median(e) / np.median(test["errors"][:, axis]))
        out[f"{name}_{axis_name}_coverage_95"] = coverage(e, s, radius)
        out[f"{name}_{axis_name}_auroc"] = auroc(test["sigma"][:, axis], s)
    return out


def seed_figures(val: dict, test: dict, unseen: dict) -> dict:
    """Every figure of one seed's model; ``ml_`` figures with maximum-likelihood factors refitted on ``val``."""
    out = {}
    radius = chi3_radius(DEFAULT_LEVEL)
    for name, axis, _ in AXES:
        e, s = test["errors"][:, axis], test["sigma"][:, axis]
        constant = fit_factor(val["errors"][:, axis], np.ones(len(val["errors"])))
        ml = fit_factor(val["errors"][:, axis], val["raw"][:, axis]) * test["raw"][:, axis]
        for prefix, sigma in (("", s), ("ml_", ml)):
            for k in CHI3_COVERAGE:
                out[f"{prefix}{name}_coverage_{k}"] = coverage(e, sigma, k)
            out[f"{prefix}{name}_coverage_95"] = coverage(e, sigma, radius)
            out[f"{prefix}{name}_nll"] = gaussian_nll(e, sigma)
        out[f"{name}_nll_constant"] = gaussian_nll(e, np.full_like(e, constant))
        confident = s <= np.median(s)
        out[f"{name}_confident_half_ratio"] = float(np.median(e[confident]) / np.median(e))
        out[f"{name}_auroc_unseen"] = auroc(s, unseen["sigma"][:, axis])
        out[f"{name}_unseen_coverage_2"] = coverage(unseen["errors"][:, axis], unseen["sigma"][:, axis], 2)
    return out


def mean_std(values) -> str:
    values = np.asarray(values, dtype=np.float64)
    std = values.std(ddof=1) if len(values) > 1 else 0.0
    return f"{values.mean():.3f} +/- {std:.3f}"


def main() -> int:
    args, out, protocol, start = start_sweep(__doc__, options)
    seeds = list(range(args.seeds))
    model = Model(8, "equivariant", protocol.width)
    key = f"{model.key}_uncertainty"
    timings = seed_runs(out, key, protocol, [*model.options, "--uncertainty"], seeds, args.resume)
    spec = protocol.spec
    _, val = held_out_split(SyntheticDataset(spec, "train"), VALIDATION_FRACTION)
    test = SyntheticDataset(spec, "test")
    unseen = SyntheticDataset(dataclasses.replace(spec, seed=args.unseen_scene_seed), "test")
    per_seed = []
    shifted = {name: ShiftedDataset(test, name) for name in SHIFTS}
    for s in seeds:
        run = out / f"{key}_s{s}"
        clean, unseen_figures = (frame_figures(run, protocol.checkpoint, d) for d in (test, unseen))
        figures = seed_figures(frame_figures(run, protocol.checkpoint, val), clean, unseen_figures)
        for name, dataset in shifted.items():
            figures.update(shift_figures(clean, frame_figures(run, protocol.checkpoint, dataset), name))
        figures.update(shift_figures(clean, unseen_figures, "unseen scene"))
        per_seed.append(figures)
    figures = {k: [f[k] for f in per_seed] for k in per_seed[0]}
    rows = ["| figure | position | orientation | target |", "|---|---|---|---|"]
    for prefix, method in (("", "conformal (default)"), ("ml_", "maximum likelihood")):
        for k, nominal in [*CHI3_COVERAGE.items(), (95, DEFAULT_LEVEL)]:
            ball = "95% ball (2.80 sigma)" if k == 95 else f"{k}-sigma ball"
            rows.append(f"| {method}: inside the {ball} | {mean_std(figures[f'{prefix}position_coverage_{k}'])} | "
                        f"{mean_std(figures[f'{prefix}orientation_coverage_{k}'])} | {nominal:.3f} +/- 0.05 |")
        rows.append(f"| {method}: NLL, per-frame sigma | {mean_std(figures[f'{prefix}position_nll'])} | "
                    f"{mean_std(figures[f'{prefix}orientation_nll'])} | below the constant's |")
    rows += [
             f"| NLL, best constant sigma (fitted on validation) | {mean_std(figures['position_nll_constant'])} | "
             f"{mean_std(figures['orientation_nll_constant'])} | - |",
             f"| median error of the 50% most confident / all | "
             f"{mean_std(figures['position_confident_half_ratio'])} | "
             f"{mean_std(figures['orientation_confident_half_ratio'])} | <= 0.7 |",
             f"| AUROC, unseen scene vs test frames | {mean_std(figures['position_auroc_unseen'])} | "
             f"{mean_std(figures['orientation_auroc_unseen'])} | >= 0.9 |",
             f"| unseen scene inside the 2-sigma ball | {mean_std(figures['position_unseen_coverage_2'])} | "
             f"{mean_std(figures['orientation_unseen_coverage_2'])} | - |"]
    shift_rows = ["| shift | median error, x the clean test frames' | inside the 95% ball | AUROC of sigma, shifted vs "
                  "clean |", "|---|---|---|---|"]
    for name in [*SHIFTS, "unseen scene"]:
        cells = [" / ".join(mean_std(figures[f"{name}_{axis}_{what}"]) for axis, _, _ in AXES)
                 for what in ("error_ratio", "coverage_95", "auroc")]
        shift_rows.append(f"| {name} | {' | '.join(cells)} |")
    n = len(seeds)
    checks = []
    for name in ("position", "orientation"):
        cov = sum(all(abs(f[f"{name}_coverage_{k}"] - v) <= 0.05 for k, v in CHI3_COVERAGE.items()) for f in per_seed)
        gate = sum(abs(f[f"{name}_coverage_95"] - DEFAULT_LEVEL) <= 0.05 for f in per_seed)
        nll = sum(f[f"{name}_nll"] < f[f"{name}_nll_constant"] for f in per_seed)
        half = sum(f[f"{name}_confident_half_ratio"] <= 0.7 for f in per_seed)
        roc = sum(f[f"{name}_auroc_unseen"] >= 0.9 for f in per_seed)
        checks.append(f"- {name}: coverage within 5 points at 1, 2 and 3 sigma in {cov} of {n} seeds, and at the 95% "
                      f"ball in {gate} of {n}; NLL below "
                      f"the constant's in {nll} of {n}; confident half at most 0.7x in {half} of {n}; AUROC at "
                      f"least 0.9 in {roc} of {n}.")
    cpu = cpu_seconds(timings)
    body = "\n".join([
        "## Per-frame uncertainty (`bench/uncertainty.py`)", "", f"Machine: {machine()}  ",
        f"Command: `{command_line()}`  ",
        f"Model: {model.label}, trained with `--uncertainty`. Protocol: {protocol.about}. Seeds {seeds}; "
        f"calibrated on {len(val)} validation frames, tested on {len(test)} test frames and on {len(unseen)} test "
        f"frames of scene seed {args.unseen_scene_seed} (never trained on). Training CPU time {cpu:.0f} s; wall "
        f"time {time.perf_counter() - start:.0f} s.", "",
        "Cells: mean +/- std over seeds. Nominal coverage is that of a 3-D isotropic Gaussian "
        "(the error norm inside k sigma).", "", *rows, "", *checks, "",
        "Under shifts (cells: position / orientation, mean +/- std over seeds; the 95% ball of the clean test "
        "frames' calibration; target: coverage falls by less than the error grows):", "", *shift_rows])
    print(body)
    write_section("uncertainty", body)
    save_json("uncertainty", {"protocol": protocol.name, "seeds": seeds, "cpu_s": cpu, "figures": figures})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
