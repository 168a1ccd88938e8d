"""Benchmark: is the per-frame covariance of ``--uncertainty`` calibrated and informative?

E-PoseNet N=8 trains with ``--uncertainty`` once per seed (the accuracy
protocol's settings); its calibration factors come from the held-out
calibration frames (the validation frames of a run trained before the
calibration split). On the synthetic test frames and on the test frames of a
scene it never saw (another scene seed), it measures: the fraction of frames
whose position (and orientation) error lies inside the 1-, 2- and 3-sigma
balls against the nominal 3-D Gaussian values; the mean negative
log-likelihood against the best constant covariance fitted on the same
held-out frames; the median error of the 50% most confident frames against
all frames; and the AUROC with which sigma tells the unseen scene's frames
from the test frames. Each figure is given for both calibrations of the same
trained model: the split-conformal factors the checkpoint carries (the
default, fitted at 95%) and maximum-likelihood factors refitted on the same
held-out frames (``--calibration ml``); their 95%-ball coverage is the level
a Mahalanobis gate uses. Under each named shift of the test frames
(eposenet_core/data/scene_shifts.py: lighting, occluders, motion blur) and
on the unseen scene it reports how much the error grows, how coverage at the
95% ball holds, and the AUROC with which sigma tells the shifted frames from
the clean ones. The same model trained with the Gaussian likelihood
(``--likelihood gaussian``) instead of the default Laplace-form one is set
beside it in the main figures.
"""
from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_seconds, save_json, seed_runs, start_sweep  # noqa: E402
from eposenet_core.runtime.checkpoint import load_checkpoint  # noqa: E402
from calibration_bounds import best_gap, confident_half_ratio, error_shape, shaped_errors  # noqa: E402
from error_vectors import map_frame_errors  # noqa: E402
from models import Model  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402

from eposenet_core.commands.train import load_splits, run_options  # noqa: E402
from eposenet_core.evaluation.inference import predict_dataset  # noqa: E402
from eposenet_core.evaluation.training_descriptors import build_database  # noqa: E402
from eposenet_core.runtime.loader import load_pose_model  # noqa: E402
from eposenet_core.runtime.model_files import load_torch_model  # noqa: E402
from eposenet_core.data.datasets.synthetic import SyntheticDataset  # noqa: E402
from eposenet_core.data.scene_shifts import SHIFTS, ShiftedDataset  # noqa: E402
from eposenet_core.evaluation.metrics import PoseErrors  # noqa: E402
from eposenet_core.runtime.uncertainty import (CHI3_COVERAGE, DEFAULT_LEVEL, auroc, chi3_radius,  # noqa: E402
                                              conformal_factor, coverage, fit_factor, gaussian_nll)

UNSEEN_SCENE_SEED = 7
AXES = (("position", 0, "m"), ("orientation", 1, "rad"))


def options(parser) -> None:
    parser.add_argument("--unseen-scene-seed", type=int, default=UNSEEN_SCENE_SEED,
                        help="scene seed of the scene the model never trained on")


def frame_figures(model, factors: np.ndarray, dataset) -> dict:
    """Per-frame errors (position m, orientation rad) and their map-frame vectors, calibrated sigmas and the
    raw scales behind them (sigma over the calibration ``factors``) of a model's answers on ``dataset``."""
    prediction = predict_dataset(model, dataset)
    errors = PoseErrors.between(prediction.position, prediction.quaternion, dataset.positions, dataset.quaternions)
    return {"errors": np.stack([errors.position_m, np.radians(errors.orientation_deg)], axis=1),
            "vectors": (prediction.position - dataset.positions,
                        map_frame_errors(prediction.quaternion, dataset.quaternions)),
            "sigma": prediction.sigma, "raw": prediction.sigma / factors}


def shape_figures(val: dict, test: dict) -> dict:
    """Per axis: the coverage of an anisotropic covariance whose 3x3 shape and conformal factor are fitted on
    ``val``, and the bounds of :func:`best_gap` on the test frames, isotropic and with their own shape."""
    out = {}
    for name, axis, _ in AXES:
        val_raw, raw = val["raw"][:, axis], test["raw"][:, axis]
        shape = error_shape(val["vectors"][axis], val_raw)
        factor = conformal_factor(shaped_errors(val["vectors"][axis], val_raw, shape), np.ones(len(val_raw)))
        distances = shaped_errors(test["vectors"][axis], raw, shape) / factor
        for k in CHI3_COVERAGE:
            out[f"shaped_{name}_coverage_{k}"] = coverage(distances, np.ones(len(distances)), k)
        out[f"shaped_{name}_coverage_95"] = coverage(distances, np.ones(len(distances)), chi3_radius(DEFAULT_LEVEL))
        out[f"{name}_best_gap"] = best_gap(test["errors"][:, axis] / raw)
        own = error_shape(test["vectors"][axis], raw)
        out[f"{name}_shaped_best_gap"] = best_gap(shaped_errors(test["vectors"][axis], raw, own))
    return out


def answerers(run: Path, checkpoint: str) -> Dict[str, Tuple[object, np.ndarray]]:
    """Per answer, (model, calibration factors): the regression
    with the checkpoint's calibration, and the retrieval-refined pose (appearance keys) with its sigma widened
    by the disagreement, built as ``eposenet-export --retrieval`` builds it (the database holds the training
    frames alone, so a held-out frame is new to it, as when the widening was calibrated)."""
    calibration = load_checkpoint(run / checkpoint)["uncertainty_calibration"]
    regression = load_pose_model(run / checkpoint)
    refined = load_torch_model(run / checkpoint)
    splits = load_splits(run_options(load_checkpoint(run / checkpoint)))
    database, _ = build_database(refined, splits.train, splits.val, calibration=splits.calibration)
    refined.retrieval = database
    widening = database.widening
    return {"regression": (regression, np.array([calibration["position"], calibration["orientation"]])),
            "refined": (refined, np.array([widening.position_factor, widening.orientation_factor]))}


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
        out[f"{name}_confident_half_ratio"] = confident_half_ratio(e, s)
        out[f"{name}_confident_half_bound"] = confident_half_ratio(e, e)
        out[f"{name}_auroc_unseen"] = auroc(s, unseen["sigma"][:, axis])
        out[f"{name}_unseen_coverage_2"] = coverage(unseen["errors"][:, axis], unseen["sigma"][:, axis], 2)
    return out


def mean_std(values) -> str:
    values = np.asarray(values, dtype=np.float64)
    std = values.std(ddof=1) if len(values) > 1 else 0.0
    return f"{values.mean():.3f} +/- {std:.3f}"


ANSWERS = {"regression": "regression", "refined": "retrieval-refined, sigma widened by the disagreement"}


def answer_figures(run: Path, checkpoint: str, tests: Dict[str, object]) -> Dict[str, Dict[str, float]]:
    """Every figure of one seed's model, per answer."""
    out = {}
    splits = load_splits(run_options(load_checkpoint(run / checkpoint)))
    for answer, (model, factors) in answerers(run, checkpoint).items():
        frames = {name: frame_figures(model, factors, dataset) for name, dataset in tests.items()}
        val = frame_figures(model, factors, splits.calibrating)
        figures = {**seed_figures(val, frames["test"], frames["unseen"]), **shape_figures(val, frames["test"])}
        for name in SHIFTS:
            figures.update(shift_figures(frames["test"], frames[name], name))
        figures.update(shift_figures(frames["test"], frames["unseen"], "unseen scene"))
        out[answer] = figures
    return out


def cells(figures: Dict[str, Dict[str, List[float]]], key: str) -> str:
    """'position | orientation' of both answers for a figure key with '{axis}' in it."""
    axes = ("position", "orientation")
    return " | ".join(mean_std(figures[a][key.format(axis=axis)]) for a in ANSWERS for axis in axes)


# the likelihoods compared: trainer options beyond --uncertainty, and the run-folder suffix
LIKELIHOODS = {"laplace": ((), "uncertainty"), "gaussian": (("--likelihood", "gaussian"), "uncertainty_gaussian")}
LIKELIHOOD_ROWS = (("coverage_1", "inside the 1-sigma ball"), ("coverage_2", "inside the 2-sigma ball"),
                   ("coverage_3", "inside the 3-sigma ball"), ("coverage_95", "inside the 95% ball"),
                   ("nll", "NLL (constant's: next row)"), ("nll_constant", "NLL, best constant sigma"),
                   ("confident_half_ratio", "confident half / all"), ("auroc_unseen", "AUROC, unseen scene"))


def likelihood_table(per_likelihood: Dict[str, List[Dict]]) -> List[str]:
    """The main figures of both likelihoods, both answers (position / orientation)."""
    rows = ["| figure | " + " | ".join(f"{lk}: {a}" for lk in per_likelihood for a in ANSWERS) + " |",
            "|---|" + "---|" * (len(per_likelihood) * len(ANSWERS))]
    for key, label in LIKELIHOOD_ROWS:
        rows.append(f"| {label} | " + " | ".join(
            " / ".join(mean_std([f[a][f"{axis}_{key}"] for f in per_seed]) for axis, _, _ in AXES)
            for per_seed in per_likelihood.values() for a in ANSWERS) + " |")
    return rows


def main() -> int:
    args, out, protocol, start = start_sweep(__doc__, options)
    seeds = list(range(args.seeds))
    model = Model(8, "equivariant", protocol.width)
    keys = {name: f"{model.key}_{suffix}" for name, (_, suffix) in LIKELIHOODS.items()}
    timings = [t for name, (extra, _) in LIKELIHOODS.items()
               for t in seed_runs(out, keys[name], protocol, [*model.options, "--uncertainty", *extra], seeds,
                                  args.resume)]
    key = keys["laplace"]
    spec = protocol.spec
    test = SyntheticDataset(spec, "test")
    unseen = SyntheticDataset(dataclasses.replace(spec, seed=args.unseen_scene_seed), "test")
    tests = {"test": test, "unseen": unseen, **{name: ShiftedDataset(test, name) for name in SHIFTS}}
    per_likelihood = {name: [answer_figures(out / f"{k}_s{s}", protocol.checkpoint, tests) for s in seeds]
                      for name, k in keys.items()}
    per_seed = per_likelihood["laplace"]
    val_frames = len(load_splits(run_options(load_checkpoint(out / f"{key}_s0" / protocol.checkpoint))).calibrating)
    figures = {a: {k: [f[a][k] for f in per_seed] for k in per_seed[0][a]} for a in ANSWERS}
    rows = ["| figure | regression: position | orientation | refined: position | orientation | target |",
            "|---|---|---|---|---|---|"]
    for prefix, method in (("", "conformal (default)"), ("ml_", "maximum likelihood")):
        for k, nominal in [*CHI3_COVERAGE.items(), (95, DEFAULT_LEVEL)]:
            ball = "95% ball (2.80 sigma)" if k == 95 else f"{k}-sigma ball"
            rows.append(f"| {method}: inside the {ball} | {cells(figures, prefix + '{axis}_coverage_' + str(k))} | "
                        f"{nominal:.3f} +/- 0.05 |")
        rows.append(f"| {method}: NLL, per-frame sigma | {cells(figures, prefix + '{axis}_nll')} | below the "
                    "constant's |")
    for k, nominal in [*CHI3_COVERAGE.items(), (95, DEFAULT_LEVEL)]:
        ellipsoid = "95% ellipsoid" if k == 95 else f"{k}-sigma ellipsoid"
        rows.append(f"| 3x3 shape fitted on the held-out frames, conformal: inside the {ellipsoid} | "
                    f"{cells(figures, 'shaped_{axis}_coverage_' + str(k))} | {nominal:.3f} +/- 0.05 |")
    rows += [f"| bound: largest gap to nominal at 1/2/3 sigma of the best factor fitted on the test frames | "
             f"{cells(figures, '{axis}_best_gap')} | <= 0.05 |",
             f"| bound, with the test frames' own 3x3 shape | {cells(figures, '{axis}_shaped_best_gap')} | <= 0.05 |",
             f"| NLL, best constant sigma (fitted on the held-out frames) | "
             f"{cells(figures, '{axis}_nll_constant')} | - |",
             f"| median error of the 50% most confident / all | {cells(figures, '{axis}_confident_half_ratio')} | "
             "<= 0.7 |",
             f"| bound: the same with the frames ranked by their own error | "
             f"{cells(figures, '{axis}_confident_half_bound')} | <= 0.7 |",
             f"| AUROC, unseen scene vs test frames | {cells(figures, '{axis}_auroc_unseen')} | >= 0.9 |",
             f"| unseen scene inside the 2-sigma ball | {cells(figures, '{axis}_unseen_coverage_2')} | - |"]
    shift_rows = ["| shift | answer | median error, x the clean test frames' | inside the 95% ball | AUROC of sigma, "
                  "shifted vs clean |", "|---|---|---|---|---|"]
    for name in [*SHIFTS, "unseen scene"]:
        for answer in ANSWERS:
            row = [" / ".join(mean_std(figures[answer][f"{name}_{axis}_{what}"]) for axis, _, _ in AXES)
                   for what in ("error_ratio", "coverage_95", "auroc")]
            shift_rows.append(f"| {name} | {answer} | {' | '.join(row)} |")
    n = len(seeds)
    checks = []
    for answer, label in ANSWERS.items():
        for name in ("position", "orientation"):
            seeds_ = [f[answer] for f in per_seed]
            cov = sum(all(abs(f[f"{name}_coverage_{k}"] - v) <= 0.05 for k, v in CHI3_COVERAGE.items())
                      for f in seeds_)
            gate = sum(abs(f[f"{name}_coverage_95"] - DEFAULT_LEVEL) <= 0.05 for f in seeds_)
            nll = sum(f[f"{name}_nll"] < f[f"{name}_nll_constant"] for f in seeds_)
            half = sum(f[f"{name}_confident_half_ratio"] <= 0.7 for f in seeds_)
            half_bound = sum(f[f"{name}_confident_half_bound"] <= 0.7 for f in seeds_)
            roc = sum(f[f"{name}_auroc_unseen"] >= 0.9 for f in seeds_)
            shaped = sum(all(abs(f[f"shaped_{name}_coverage_{k}"] - v) <= 0.05 for k, v in CHI3_COVERAGE.items())
                         for f in seeds_)
            reachable = [sum(f[f"{name}_{bound}"] <= 0.05 for f in seeds_) for bound in ("best_gap", "shaped_best_gap")]
            checks.append(f"- {label}, {name}: coverage within 5 points at 1, 2 and 3 sigma in {cov} of {n} seeds "
                          f"({shaped} of {n} with the fitted 3x3 shape), and at the 95% ball in {gate} of {n}; "
                          f"reachable at all by one factor fitted on the test frames in {reachable[0]} of {n} "
                          f"({reachable[1]} of {n} with their own shape); NLL below the constant's in {nll} of {n}; "
                          f"confident half at most 0.7x in {half} of {n} (ranked by the errors themselves: "
                          f"{half_bound} of {n}); AUROC at least 0.9 in {roc} of {n}.")
    cpu = cpu_seconds(timings)
    body = "\n".join([
        "## Per-frame uncertainty (`bench/uncertainty.py`)", "", f"Machine: {machine()}  ",
        f"Command: `{command_line()}`  ",
        f"Model: {model.label}, trained with `--uncertainty`. Protocol: {protocol.about}. Seeds {seeds}; "
        f"calibrated on the run's {val_frames} held-out frames (its calibration split, or its validation frames "
        f"for a run without one), tested on {len(test)} test frames and on "
        f"{len(unseen)} test frames of scene seed {args.unseen_scene_seed} (never trained on). Two answers of each "
        "trained model: its regression with the checkpoint's sigma, and the retrieval-refined pose (appearance "
        "keys) whose sigma is widened by the regression-retrieval disagreement and calibrated again "
        f"(runtime/disagreement.py). Training CPU time {cpu:.0f} s; wall time {time.perf_counter() - start:.0f} s.",
        "", "Cells: mean +/- std over seeds. Nominal coverage is that of a 3-D isotropic Gaussian "
        "(the error norm inside k sigma). The 3x3-shape rows publish sigma^2 times a map-frame shape (trace 3) "
        "fitted with the factor on the held-out frames, and count the Mahalanobis norm inside k. The bound rows "
        "ask whether any calibration factor could meet the 5-point target: they fit it on the test frames "
        "themselves, to the smallest largest gap at 1, 2 and 3 sigma (a bound no calibration reaches, since it "
        "never sees those frames); the confident half's bound ranks the frames by their own error, which no sigma "
        "beats.", "", *rows, "", *checks, "",
        "Under shifts (cells: position / orientation, mean +/- std over seeds; the 95% ball of the clean test "
        "frames' calibration; target: coverage falls by less than the error grows):", "", *shift_rows, "",
        "The likelihood the scales are trained by (`--likelihood`; laplace, the default, is the table above; "
        "conformal calibration; cells: position / orientation, mean +/- std over seeds):", "",
        *likelihood_table(per_likelihood)])
    print(body)
    write_section("uncertainty", body)
    gaussian = {a: {k: [f[a][k] for f in per_likelihood["gaussian"]] for k in per_seed[0][a]} for a in ANSWERS}
    save_json("uncertainty", {"protocol": protocol.name, "seeds": seeds, "cpu_s": cpu,
                              "figures": figures["regression"], "refined_figures": figures["refined"],
                              "gaussian_figures": gaussian["regression"],
                              "gaussian_refined_figures": gaussian["refined"]})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
