"""Benchmark: do the choices made on the validation frames transfer to a route the training never took?

The export makes its choices on the run's held-out frames: the checkpoint (last.ckpt, the end of the cosine
schedule; best.ckpt, the best validation score, beside it) and the fusion rule (neighbours, temperature, the
lookup's weights; fitted as ``eposenet-export --retrieval`` fits it) on the validation frames; the rule of
rolled queries on them rolled in +/-180 deg; for a model with uncertainty the refined sigma's widening weights
on the validation frames and its calibration factors on the calibration frames. For each seed's run of
``bench/camera_worlds.py`` this script sets each choice beside the one a user who could see the test route
would make (and beside another choice a user can make: ``--fusion-weights independent``): best.ckpt beside
last.ckpt, the fusion fitted on the test route itself (in-sample: the most the rule can give) beside the one
fitted on validation, the rolled rule fitted on the ``handheld`` route's rolled frames, the widening weights
and factors fitted on the test route; with the test errors (or, for sigma, the test coverage and likelihood)
of each and the difference, 95% intervals paired by seed; and the refined sigma calibrated per sigma bin
(``eposenet-export --sigma-bins``) beside the one factor per axis the export ships. Run
``bench/camera_worlds.py --world W`` (with the same ``--recipe``, ``--epochs`` and ``--mapping-frames``) first:
it renders the data and trains the runs.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from camera_worlds import (MAPPING_FRAMES, RECIPES, ball_figures, ekf_figures, fit_terms, length_title,  # noqa: E402
                           run_dir, world_name)
from common import save_json  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402
from retrieval import stacked  # noqa: E402
from seed_tables import compare  # noqa: E402
from stats import mean_std, seed_medians  # noqa: E402

from eposenet_core.commands.train import load_splits, run_options  # noqa: E402
from eposenet_core.data.camera_world.worlds import CONDITIONS, WORLDS  # noqa: E402
from eposenet_core.data.datasets.base import PoseDataset  # noqa: E402
from eposenet_core.data.datasets.seven_scenes import SevenScenesDataset  # noqa: E402
from eposenet_core.evaluation.baselines import nearest_neighbour_errors  # noqa: E402
from eposenet_core.evaluation.inference import describe_dataset, predict_variants_dataset  # noqa: E402
from eposenet_core.evaluation.metrics import PoseErrors  # noqa: E402
from eposenet_core.evaluation.training_descriptors import MIN_ROLLED_FRAMES, build_database, refined_terms  # noqa: E402
from eposenet_core.runtime.disagreement import calibrated_widening, fit_widening  # noqa: E402
from eposenet_core.runtime.checkpoint import load_checkpoint  # noqa: E402
from eposenet_core.runtime.model_files import load_torch_model  # noqa: E402
from eposenet_core.runtime.named_outputs import LOOKUP, REFINED, REGRESSION, NamedOutputModel  # noqa: E402
from eposenet_core.runtime.retrieval import (APPEARANCE, DEFAULT_FUSION_WEIGHTS, INDEPENDENT,  # noqa: E402
                                             RetrievalDatabase, fit_fusion)
from eposenet_core.runtime.uncertainty import (DEFAULT_LEVEL, chi3_radius, coverage, frames_needed,  # noqa: E402
                                               gaussian_nll)
from eposenet_core.runtime.vocabulary import Prediction  # noqa: E402

# (row key, what the published pose is made of)
CHOICES = (("last_val", "last.ckpt, fusion fitted on validation (what the export ships)"),
           ("last_test", "last.ckpt, fusion fitted on the test route"),
           ("best_val", "best.ckpt, fusion fitted on validation"),
           ("best_test", "best.ckpt, fusion fitted on the test route"),
           ("independent_val", "last.ckpt, independent weights fitted on validation (`--fusion-weights "
            "independent`)"),
           ("independent_test", "last.ckpt, independent weights fitted on the test route"))
# (row key prefix, checkpoint, how the fusion's weights are fitted)
BUILDS = (("last", "last", DEFAULT_FUSION_WEIGHTS), ("best", "best", DEFAULT_FUSION_WEIGHTS),
          ("independent", "last", INDEPENDENT))
SHIPPED = "last"  # the build a run folder exports with the default options
SIGMA_BINS = 3  # the bins set beside the shipped one-factor calibration: thirds, as the confident third is taken


def answers(run: Path, test: SevenScenesDataset) -> Tuple[Dict[str, Dict], NamedOutputModel]:
    """Per checkpoint and fusion choice (BUILDS), the test errors of the published pose (and of the regression
    and the thumbnail-key lookup), and the fusion each choice took; and the model the export ships (last.ckpt
    with the database it builds, appearance keys, its fusion the one fitted on validation)."""
    splits = load_splits(run_options(load_checkpoint(run)))
    out: Dict[str, Dict] = {}
    shipped = None
    for prefix, checkpoint, weights in BUILDS:
        model = load_torch_model(run / f"{checkpoint}.ckpt")
        model.retrieval, _ = build_database(model, splits.train, splits.val, APPEARANCE,
                                            calibration=splits.calibration, fusion_weights=weights)
        database = model.retrieval
        regression, keys, phases = describe_dataset(model, test, appearance_offsets=database.query_offsets_deg)
        on_test, _ = fit_fusion(database, regression, keys, phases, test.positions, test.quaternions,
                                weights=weights)
        on_validation = database.fusion
        for fitted, fusion in (("val", on_validation), ("test", on_test)):
            database.fusion = fusion
            variants = predict_variants_dataset(model, test)
            errors = {k: PoseErrors.between(variants[k].position, variants[k].quaternion, test.positions,
                                            test.quaternions) for k in (REFINED, REGRESSION, LOOKUP)}
            out[f"{prefix}_{fitted}"] = {"errors": errors, "fusion": fusion.to_dict()}
        database.fusion = on_validation
        if prefix == SHIPPED:
            shipped = model
    return out, shipped


def rolled_transfer(model: NamedOutputModel, handheld: SevenScenesDataset) -> Optional[Dict[str, PoseErrors]]:
    """The handheld route's published-pose errors with the rolled rule the export fitted on rolled validation
    frames (``shipped``) and with one fitted on the handheld frames that take it (``on_test``); None where
    the export fitted no rule of its own or too few handheld frames take one. ``model``'s rule is kept."""
    database = model.retrieval
    shipped = database.rolled_fusion
    if database.rolled_fusion is None:
        return None
    regression, keys, phases = describe_dataset(model, handheld, appearance_offsets=database.query_offsets_deg)
    far = database.rolled_queries(keys, phases)
    if far.sum() < MIN_ROLLED_FRAMES:
        return None
    sigma = None if regression.sigma is None else regression.sigma[far]
    on_test, _ = fit_fusion(database, Prediction(regression.position[far], regression.quaternion[far], sigma),
                            keys[far], phases[far], handheld.positions[far], handheld.quaternions[far])
    out = {}
    for name, rule in (("shipped", shipped), ("on_test", on_test)):
        database.rolled_fusion = rule
        refined = predict_variants_dataset(model, handheld)[REFINED]
        out[name] = PoseErrors.between(refined.position, refined.quaternion, handheld.positions, handheld.quaternions)
    database.rolled_fusion = shipped
    return out


def sigma_terms(model: NamedOutputModel, database: RetrievalDatabase, frames: PoseDataset) -> Tuple[np.ndarray, ...]:
    """(the regression's sigma, then refined_terms: disagreement, refined errors, dissimilarity, planar errors)
    of held-out ``frames`` answered with ``database``, what the refined sigma is widened and calibrated from."""
    regression, keys, phases = describe_dataset(model, frames, key_view=database.key_view,
                                                appearance_offsets=database.query_offsets_deg)
    return (regression.sigma, *refined_terms(database, regression, keys, phases,
                                             (frames.positions, frames.quaternions)))


def sigma_transfer(model: NamedOutputModel, test_terms: Tuple[np.ndarray, ...]) -> Dict[str, List[float]]:
    """For a run with uncertainty, given the test route's :func:`sigma_terms`, the refined sigma's choices
    against the test route's own: the 95%-ball coverage per axis with the shipped factors (calibration frames)
    and the factors' ratio to those that would calibrate the test route; and the test route's Gaussian NLL
    per frame (both axes, nats) with the shipped widening weights and with weights fitted on the test route,
    each with factors calibrated on the test route, so that the weights alone differ."""
    shipped = model.retrieval.widening
    network_sigma, spread, errors, unlike, planar = test_terms
    on_test = calibrated_widening(shipped, network_sigma, spread, errors, unlike, planar)
    fitted_on_test = fit_widening(network_sigma, spread, errors, unlike, planar)

    def nll(widening) -> float:
        sigma = widening.widened(network_sigma, spread, unlike)
        return sum(gaussian_nll(errors[:, axis], sigma[:, axis]) for axis in (0, 1))

    sigma = shipped.widened(network_sigma, spread, unlike)
    return {"coverage": [coverage(errors[:, axis], sigma[:, axis], chi3_radius(DEFAULT_LEVEL)) for axis in (0, 1)],
            "factor_ratio": [shipped.position_factor / on_test.position_factor,
                             shipped.orientation_factor / on_test.orientation_factor],
            "nll_shipped_weights": [nll(on_test)], "nll_test_weights": [nll(fitted_on_test)],
            "weights": [shipped.position_weight, shipped.orientation_weight, fitted_on_test.position_weight,
                        fitted_on_test.orientation_weight]}


def binned_transfer(model: NamedOutputModel, run: Path, test_terms: Tuple[np.ndarray, ...]
                    ) -> Optional[Dict[str, Dict]]:
    """For a run with uncertainty, given the test route's :func:`sigma_terms`, the test route's figures with
    the refined sigma the export ships (one factor per axis) and with the same widening calibrated per
    SIGMA_BINS bins on the same calibration frames (``eposenet-export --sigma-bins``): the 95%-ball coverage
    per axis, of all frames and of the most confident third, and what robot_localization and AMCL meet
    (camera_worlds.ekf_figures); None with fewer calibration frames than the bins need."""
    database, shipped = model.retrieval, model.retrieval.widening
    splits = load_splits(run_options(load_checkpoint(run)))
    if splits.calibration is None or len(splits.calibration) < SIGMA_BINS * frames_needed(DEFAULT_LEVEL):
        return None
    binned = calibrated_widening(shipped, *sigma_terms(model, database, splits.calibration), bins=SIGMA_BINS)
    if not np.allclose([binned.position_factor, binned.orientation_factor],
                       [shipped.position_factor, shipped.orientation_factor], rtol=1e-6):
        raise RuntimeError(f"{run}: the calibration frames' terms do not give the factors the export fitted")
    network_sigma, spread, errors, unlike, planar = test_terms
    out = {}
    for name, widening in (("one factor", shipped), (f"{SIGMA_BINS} bins", binned)):
        sigma = widening.widened(network_sigma, spread, unlike)
        figures = {**ekf_figures(errors, planar, sigma, fit_terms(widening.covariance, sigma)),
                   **ball_figures(errors, sigma)}
        figures["position factors"] = list(widening.bins[0].factors) if widening.bins else [widening.position_factor]
        out[name] = figures
    return out


def binned_table(binned: List[Dict[str, Dict]]) -> List[str]:
    """:func:`binned_transfer`'s figures per seed and calibration."""
    lines = ["", f"The refined sigma calibrated with one factor per axis (what the export ships) and per {SIGMA_BINS} "
             f"bins of its uncalibrated value (`--sigma-bins {SIGMA_BINS}`, on the same calibration frames), per "
             "seed, on the test route: 95%-ball coverage of all frames and of the most confident third by each row's "
             "own sigma, what a gate keeps (position / orientation; target 0.95), the share robot_localization "
             "rejects at the threshold the model states for 95% (6-D; x, y, yaw; target 0.05 +/- 0.03), squared "
             "Mahalanobis distance over d under the variance-matched covariance (target 0.7-1.5), the AMCL seeds "
             "inside 3 sigma (target 0.99) and the position factors, lowest bin first:", "",
             "| seed | calibration | 95% ball | confident third | rejected 6-D / planar | squared / d, 6-D / planar "
             "| seeds inside 3 sigma | position factors |", "|---|---|---|---|---|---|---|---|"]
    for seed, figures in enumerate(binned):
        for name, f in figures.items():
            lines.append(f"| {seed} | {name} | {f['position 95% ball']:.2f} / {f['orientation 95% ball']:.2f} | "
                         f"{f['position confident third']:.2f} / {f['orientation confident third']:.2f} | "
                         f"{f['pose rejected']:.2f} / {f['planar rejected']:.2f} | {f['pose squared / d']:.2f} / "
                         f"{f['planar squared / d']:.2f} | {f['seeds inside 3 sigma']:.2f} | "
                         + "/".join(f"{v:.2f}" for v in f["position factors"]) + " |")
    return lines


def sigma_table(sigmas: List[Dict[str, List[float]]]) -> List[str]:
    """The refined sigma's choices per seed, as :func:`sigma_transfer` measured them."""
    lines = ["", "The refined pose's sigma, per seed: the test route's coverage of the 95% ball with the factors "
             "the calibration frames gave (target 0.95), those factors over the ones that would calibrate the test "
             "route, and the test route's Gaussian NLL per frame (nats, both axes) with the widening weights fitted "
             "on validation minus with weights fitted on the test route (each calibrated on the test route; "
             "positive: the shipped weights fit it worse):", "",
             "| seed | 95% ball holds, position / orientation | shipped factor / test route's | NLL difference | "
             "disagreement weights, shipped -> test route's |", "|---|---|---|---|---|"]
    for seed, s in enumerate(sigmas):
        lines.append(f"| {seed} | {s['coverage'][0]:.2f} / {s['coverage'][1]:.2f} | {s['factor_ratio'][0]:.2f} / "
                     f"{s['factor_ratio'][1]:.2f} | {s['nll_shipped_weights'][0] - s['nll_test_weights'][0]:+.3f} | "
                     f"{s['weights'][0]:.1f}/{s['weights'][1]:.1f} -> {s['weights'][2]:.1f}/{s['weights'][3]:.1f} |")
    return lines


def fusion_text(fusions: List[Dict]) -> str:
    """The fusion each seed took: neighbours k, temperature T, the lookup's position / orientation weights."""
    return "; ".join(f"k{f['neighbours']} T{f['temperature']:g} w{f['position_weight']:.1f}/"
                     f"{f['orientation_weight']:.1f}" for f in fusions)


def splits_mode(run: Path) -> str:
    """Where the run's held-out frames came from: ``--val-data OTHER``, or its --val-split as the trainer
    resolved it for this data."""
    options = run_options(load_checkpoint(run))
    return f"--val-data {options.val_data}" if options.val_data is not None else f"--val-split {options.val_split}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--world", choices=WORLDS, default="room")
    parser.add_argument("--condition", choices=CONDITIONS, default="same")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--recipe", choices=RECIPES, default="default", help="whose runs (default: the default's)")
    parser.add_argument("--epochs", type=int, help="the runs' training length (default: the trainer's default)")
    parser.add_argument("--mapping-frames", type=int, default=MAPPING_FRAMES, help="the runs' mapping recording")
    args = parser.parse_args()
    world = world_name(args.world, args.mapping_frames)
    out = Path("bench/runs/worlds") / world
    runs = [run_dir(out, args.recipe, args.epochs, seed) for seed in range(args.seeds)]
    missing = [str(run) for run in runs if not (run / "timing.json").exists()]
    if missing:
        length = f" --epochs {args.epochs}" if args.epochs else ""
        print(f"fit_transfer: no finished run in {', '.join(missing)}; run bench/camera_worlds.py --world "
              f"{args.world} --seeds {args.seeds} --recipe {args.recipe}{length} --mapping-frames "
              f"{args.mapping_frames} first", file=sys.stderr)
        return 1
    test = SevenScenesDataset(out / "data" / args.condition, "test")
    train_set = SevenScenesDataset(out / "data" / "mapping", "train")
    per_run, models = (list(built) for built in zip(*[answers(run, test) for run in runs]))
    published = {key: stacked([r[key]["errors"][REFINED] for r in per_run]) for key, _ in CHOICES}
    lookup16 = nearest_neighbour_errors(train_set, test)
    lines = ["| choice | published pose | regression | thumbnail-key lookup | fusion per seed |",
             "|---|---|---|---|---|"]
    for key, label in CHOICES:
        cells = []
        for answer in (REFINED, REGRESSION, LOOKUP):
            p, o = stacked([r[key]["errors"][answer] for r in per_run])
            cells.append(f"{mean_std(p)[0]:.3f} +/- {mean_std(p)[1]:.3f} m / {mean_std(o)[0]:.1f} deg")
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {fusion_text([r[key]['fusion'] for r in per_run])} |")
    lines.append(f"| 16x12 colour lookup | {np.median(lookup16.position_m):.3f} m / "
                 f"{np.median(lookup16.orientation_deg):.1f} deg | | | |")
    findings, figures = [], {}
    for a, b, claim in (("last_val", "last_test", "fusion fitted on validation minus fitted on the test route"),
                        ("last_val", "best_val", "last.ckpt minus best.ckpt, fusion fitted on validation"),
                        ("independent_val", "last_val", "independent minus correlated weights, last.ckpt, fitted on "
                         "validation")):
        line, figures[f"{a}_minus_{b}"] = compare(claim, published[a], published[b], paired_seeds=True)
        findings.append(line)
    rolled = [rolled_transfer(model, SevenScenesDataset(out / "data" / "handheld", "test")) for model in models]
    if all(r is not None for r in rolled):
        line, figures["rolled_shipped_minus_on_test"] = compare(
            "under handheld, the rolled rule fitted on rolled validation frames minus one fitted on the handheld "
            "route's rolled frames", stacked([r["shipped"] for r in rolled]), stacked([r["on_test"] for r in rolled]),
            paired_seeds=True)
        findings.append(line)
    else:
        findings.append(f"- the rolled rule: {sum(r is None for r in rolled)} of {len(runs)} seeds fitted none of "
                        f"their own or too few handheld frames take it, so there is no comparison")
    terms = [None if model.retrieval.widening is None else sigma_terms(model, model.retrieval, test)
             for model in models]
    sigmas = [None if t is None else sigma_transfer(model, t) for model, t in zip(models, terms)]
    binned = [None if t is None else binned_transfer(model, run, t) for model, run, t in zip(models, runs, terms)]
    sigma_lines = []
    if all(s is not None for s in sigmas):
        sigma_lines = sigma_table(sigmas) + (binned_table(binned) if all(b is not None for b in binned) else [
            "", f"(No sigma bins beside it: {SIGMA_BINS} bins need {SIGMA_BINS * frames_needed(DEFAULT_LEVEL)} "
            "calibration frames.)"])
    splits = load_splits(run_options(load_checkpoint(runs[0])))
    body = "\n".join([
        f"## Do the export's choices transfer to a new route? World `{world}`, condition `{args.condition}`, "
        f"recipe `{args.recipe}`{length_title(args.epochs)} (`bench/fit_transfer.py`)", "", f"Machine: {machine()}  ",
        f"Command: `{command_line()}`  ",
        f"The runs of `bench/camera_worlds.py --world {args.world} --recipe {args.recipe}"
        f"{f' --epochs {args.epochs}' if args.epochs else ''}"
        f"{'' if world == args.world else f' --mapping-frames {args.mapping_frames}'}` (seeds "
        f"{list(range(args.seeds))}); {len(splits.train)} training, {len(splits.val)} validation and "
        f"{len(splits.calibration) if splits.calibration is not None else 0} calibration frames "
        f"(`{splits_mode(runs[0])}`), "
        f"{len(test)} test frames. A fusion fitted on the test route is fitted and scored on the same frames: "
        "the most any rule could give, not a figure a user can reach.", "",
        "Cells: median error on the test route, mean +/- std over seeds.", "", *lines, "",
        "The cost of each choice (first minus second; positive: the first errs more), published pose, "
        "paired by seed:", "", *findings, *sigma_lines])
    print(body)
    name = f"fit_transfer_{world}_{args.condition}" + ("" if args.recipe == "default" else f"_{args.recipe}") + (
        f"_e{args.epochs}" if args.epochs else "")
    write_section(name, body)
    save_json(name, {
        "sigma": sigmas, "binned": binned, "intervals": figures,
        "fusions": {key: [r[key]["fusion"] for r in per_run] for key, _ in CHOICES},
        "means": {key: [mean_std(v[0])[0], mean_std(v[1])[0]] for key, v in published.items()},
        # per seed (m, deg), so that later sections can pool paired differences over worlds
        "seed_medians": {key: np.stack([seed_medians(v[0]), seed_medians(v[1])], axis=1).tolist()
                         for key, v in published.items()}})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
