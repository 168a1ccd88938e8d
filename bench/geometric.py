"""Benchmark: the geometric pose (SIFT matched against the keyframes the retrieval proposes and those whose
plain thumbnails look most like the frame, PnP in RANSAC) on a camera-like world, per condition, beside the
same from the retrieval's candidates alone (what maps of format 1 did), the refined pose, the regression, the
16x12 lookup and an hloc-like baseline without the network (the same map, features and PnP; candidates from
the 16x12 lookup, its pose the fallback); and the published pose over the better of the model's own lookup
and its regression (issue 35's ratio, which it sets the refined pose).

For each seed's run of ``bench/camera_worlds.py`` (the default recipe's, or ``--recipe``'s and ``--epochs``')
the map is built and calibrated as ``eposenet-export`` does by default (keyframes of the training frames, depth
from the renders, calibration and prior limits fitted on the calibration frames), then every test frame of
every condition is localized as the node localizes it. Cells: median m / deg (mean over seeds), the fractions
within (5 cm, 5 deg) and (0.25 m, 2 deg), the share of frames that fell back; differences with 95% intervals
paired by seed. The latency of the node's inference path with and without the map, on seed 0 exported to
ONNX, follows. For runs with ``--uncertainty`` the published covariance closes it: coverage of the published
sigma and what robot_localization's gate and AMCL's seed meet in it (issue 35's targets), each frame's
covariance the fit of the answer that went out, as the node publishes it. Run ``bench/camera_worlds.py --world
W --width 640`` (with the same ``--recipe``, ``--epochs`` and ``--mapping-frames``) first: it renders the data
and trains the runs.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from dataclasses import replace
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from camera_worlds import (MAPPING_FRAMES, RECIPES, TEST_FRAMES, Published, add_sigma_figures,  # noqa: E402
                           ekf_table, length_title, render, run_dir, sigma_table, test_tag, unseen_name,
                           unseen_scene, world_name)
from common import save_json  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402
from retrieval import exported_model  # noqa: E402
from seed_tables import Errors, compare, within  # noqa: E402
from stats import mean_std  # noqa: E402

from eposenet_core.data.camera_calibration import dataset_intrinsics  # noqa: E402
from eposenet_core.data.camera_world.worlds import CONDITIONS, WORLDS  # noqa: E402
from eposenet_core.data.datasets.base import PoseDataset  # noqa: E402
from eposenet_core.data.datasets.seven_scenes import SevenScenesDataset  # noqa: E402
from eposenet_core.evaluation.baselines import thumbnails  # noqa: E402
from eposenet_core.evaluation.geometric_inference import calibrate_map, geometric_dataset  # noqa: E402
from eposenet_core.evaluation.map_building import build_map  # noqa: E402
from eposenet_core.evaluation.metrics import PoseErrors  # noqa: E402
from eposenet_core.evaluation.training_descriptors import build_database  # noqa: E402
from eposenet_core.runtime.geometric_pose import GEOMETRIC, GeometricRefiner, GeometricSettings  # noqa: E402
from eposenet_core.runtime.intrinsics import CameraIntrinsics  # noqa: E402
from eposenet_core.runtime.local_features import detect  # noqa: E402
from eposenet_core.runtime.named_outputs import LOOKUP, REFINED, REGRESSION  # noqa: E402
from eposenet_core.runtime.retrieval import APPEARANCE  # noqa: E402
from eposenet_core.runtime.answer_covariance import answer_fits  # noqa: E402
from eposenet_core.runtime.uncertainty import PLANAR, CovarianceFit  # noqa: E402
from eposenet_ros.published_covariance import PublishedCovariance  # noqa: E402

HLOC = "hloc_like"
LOOKUP16 = "lookup16x12"
RETRIEVED = "retrieved_candidates"  # the geometric pose from the retrieval's candidates alone (a format-1 map)
COLUMNS = ((GEOMETRIC, "geometric (published)"), (REFINED, "refined (no map)"), (REGRESSION, "regression"),
           (HLOC, "hloc-like, no network"), (LOOKUP16, "16x12 lookup"))
SEEDED = (GEOMETRIC, REFINED, REGRESSION)  # the answers that depend on the seed's run
FINE, COARSE = (0.05, 5.0), (0.25, 2.0)
COARSE_WRONG = (0.25, 5.0)  # a published geometric pose off by more than this is a wrong one
WRONG = "wrong_geometric"   # the share of frames published geometrically and wrong


def seed_answers(run: Path, tests: Dict[str, PoseDataset], intrinsics: Optional[CameraIntrinsics] = None,
                 sigmas: Optional[Dict[str, Dict[str, list]]] = None, unseen: Optional[PoseDataset] = None
                 ) -> Tuple[Dict, Dict, GeometricRefiner, Any, Dict]:
    """Per condition the errors of the published geometric pose, the refined pose and the regression of one
    run, and each condition's fallback reasons (shares of its frames); with the run's refiner and splits (for
    the baseline) and what its map holds and cost (build time, file size). ``intrinsics``: the camera's, by
    default what the training data records. For a run with uncertainty, the published pose's sigma figures
    (camera_worlds' ``add_sigma_figures``, against the ``unseen`` scene's) are appended to ``sigmas``."""
    model, splits = exported_model(run)
    model.retrieval, _ = build_database(model, splits.train, splits.val, APPEARANCE,
                                        calibration=splits.calibration)
    started = time.perf_counter()
    lmap = build_map(splits.train, model.retrieval.positions, model.retrieval.quaternions,
                     intrinsics or dataset_intrinsics(splits.train))
    built_s = time.perf_counter() - started
    with tempfile.TemporaryDirectory() as folder:
        lmap.save(Path(folder) / "model.map.npz")
        size = (Path(folder) / "model.map.npz").stat().st_size
    stats = {"frames": len(splits.train), "keyframes": len(lmap), "points": len(lmap.points), "build_s": built_s,
             "bytes": size}
    refiner = GeometricRefiner(lmap)
    report = calibrate_map(model, refiner, splits.calibrating)
    print(f"{run.name}: map of {len(lmap)} keyframes, {len(lmap.points)} points; held-out frames {report}", flush=True)
    retrieved = GeometricRefiner(lmap, replace(refiner.settings, lookup_candidates=0))  # as maps of format 1
    errors, fallbacks = {}, {RETRIEVED: {}, WRONG: {}}
    uncertain = sigmas is not None and model.metadata.get("uncertainty")
    same_sigma: Optional[np.ndarray] = None
    fits = answer_fits(model, True, refiner) if uncertain else {}
    unseen_sigma = published_sigma(fits, *geometric_dataset(model, refiner, unseen))[0] \
        if uncertain and unseen is not None else None
    for condition in sorted(tests, key=lambda c: c != "same"):  # same first: the others' sigma is told from it
        test = tests[condition]
        variants, outcomes = geometric_dataset(model, refiner, test)
        without, alone = geometric_dataset(model, retrieved, test)
        variants[RETRIEVED] = without[GEOMETRIC]
        errors[condition] = {k: PoseErrors.between(variants[k].position, variants[k].quaternion, test.positions,
                                                   test.quaternions)
                             for k in (GEOMETRIC, RETRIEVED, *SEEDED[1:], LOOKUP)}
        if uncertain:
            sigma, terms = published_sigma(fits, variants, outcomes)
            same_sigma = sigma if condition == "same" else same_sigma
            e = errors[condition][GEOMETRIC]
            add_sigma_figures(sigmas.setdefault(condition, {}),
                              np.stack([e.position_m, np.radians(e.orientation_deg)], axis=1), e.planar, sigma,
                              terms, same_sigma, unseen_sigma)
        fallbacks[condition] = {reason: count / len(outcomes) for reason, count in reasons(outcomes).items()}
        published = np.array([o.accepted for o in outcomes])
        wrong = ~within_pose(errors[condition][GEOMETRIC], *COARSE_WRONG)
        fallbacks[WRONG][condition] = float(np.mean(published & wrong))
        fallbacks[RETRIEVED][condition] = sum(reasons(alone).values()) / len(alone)
    return errors, fallbacks, retrieved, splits, stats


def published_sigma(fits: Dict[str, Optional[CovarianceFit]], variants: Dict, outcomes: List
                    ) -> Tuple[np.ndarray, Published]:
    """The quantile sigma [N, 2] of the pose published with the map (the geometric pose's where it was accepted,
    else the refined pose's) and what the node sends for it: each frame's variance-matched and seed sigma under
    the fit of the answer that went out (``fits``, runtime/answer_covariance's), and the 95% thresholds the node
    states for them (the larger over the answers, as the node logs them)."""
    published = PublishedCovariance("variance", fits)
    sigma = np.asarray(variants[GEOMETRIC].sigma, np.float64)
    sources = [GEOMETRIC if o.accepted else REFINED for o in outcomes]
    variance = np.stack([published.sigma(s, source) for s, source in zip(sigma, sources)])
    seed = np.stack([published.seed_sigma(s, source) for s, source in zip(sigma, sources)])
    stated = published.thresholds()
    level = f"{100 * published.level:g}"
    return sigma, Published(variance, {"pose": stated.get(f"pose0_rejection_threshold_{level}"),
                                       PLANAR: stated.get(f"planar_rejection_threshold_{level}")}, seed)


def over_own_answers(stacked: Dict[str, Errors]) -> Tuple[float, float]:
    """The published pose's median error over the better of the model's own lookup's and its regression's, per
    seed, then the mean over seeds: (position, orientation)."""
    def medians(key: str, axis: int) -> np.ndarray:
        return np.median(stacked[key][axis], axis=1)

    return tuple(float(np.mean(medians(GEOMETRIC, a) / np.maximum(np.minimum(medians(LOOKUP, a),
                                                                             medians(REGRESSION, a)), 1e-9)))
                 for a in (0, 1))


def within_pose(errors: PoseErrors, metres: float, degrees: float) -> np.ndarray:
    """Per frame, whether its error lies within ``metres`` and ``degrees``."""
    return (errors.position_m <= metres) & (errors.orientation_deg <= degrees)


def reasons(outcomes) -> Dict[str, int]:
    """How many frames fell back for each reason."""
    fell = [o.source for o in outcomes if not o.accepted]
    return {reason: fell.count(reason) for reason in sorted(set(fell))}


def baseline_answers(refiner: GeometricRefiner, splits, test: PoseDataset) -> Tuple[Dict, float]:
    """The hloc-like baseline and the 16x12 lookup on ``test``: candidates from the 16x12 lookup over the
    database frames (the training frames, as the model's), its nearest frame's pose where PnP fails."""
    database = thumbnails(splits.train)
    positions, quaternions = splits.train.positions, splits.train.quaternions
    queries = thumbnails(test)
    distances = (queries ** 2).sum(1)[:, None] - 2 * queries @ database.T + (database ** 2).sum(1)[None]
    order = np.argsort(distances, axis=1)[:, :refiner.settings.retrieved_frames]
    hloc_p, hloc_q, fell = positions[order[:, 0]].copy(), quaternions[order[:, 0]].copy(), 0
    for i in range(len(test)):
        answer = refiner.solve(test.load_image(i), order[i])
        if answer.accepted:
            hloc_p[i], hloc_q[i] = answer.position, answer.quaternion
        else:
            fell += 1
    return ({HLOC: PoseErrors.between(hloc_p, hloc_q, test.positions, test.quaternions),
             LOOKUP16: PoseErrors.between(positions[order[:, 0]], quaternions[order[:, 0]], test.positions,
                                          test.quaternions)}, fell / len(test))


def latency(run: Path, test: SevenScenesDataset, folder: Path, frames: int = 30) -> Dict[str, float]:
    """Median ms per frame of the node's inference path (decode excepted: ``PoseEstimator.estimate_rgb``) on
    the run exported with ``--map`` as ONNX: the network alone, with the refined pose, with the geometric pose
    (its features detected while the network runs) and with it from the retrieval's candidates alone; and of the
    SIFT detection alone. Interleaved frame by
    frame, so all share the machine's noise."""
    from eposenet_core.commands.export import cli as export
    from eposenet_ros.pose_estimator import PoseEstimator

    model = folder / "model.onnx"
    assert export([str(run), "-o", str(model), "--map"]) == 0
    estimators = {"network alone": PoseEstimator(model, refine=False, num_threads=2),
                  "refined": PoseEstimator(model, geometric=None, num_threads=2),
                  "geometric": PoseEstimator(model, num_threads=2),
                  "geometric, retrieval's candidates alone": PoseEstimator(
                      model, geometric=GeometricSettings(lookup_candidates=0), num_threads=2)}
    times: Dict[str, List[float]] = {name: [] for name in (*estimators, "SIFT features")}
    max_features = estimators["geometric"].refiner.settings.max_features
    for i in range(min(frames, len(test))):
        rgb = test.load_image(i)
        for name, estimator in estimators.items():
            times[name].append(estimator.estimate_rgb(rgb).inference_s)
        start = time.perf_counter()
        detect(rgb, max_features)
        times["SIFT features"].append(time.perf_counter() - start)
    return {name: 1000 * float(np.median(values)) for name, values in times.items()}


def answer_table(per_seed: List[Dict], baselines: Dict, fallbacks: List[Dict], label: str
                 ) -> Tuple[Dict[str, Dict[str, Errors]], List[str], List[str], Dict]:
    """(each answer's errors stacked over seeds, the table with a row per test set, the differences of the
    geometric pose (what the export's default map publishes) from the 16x12 lookup, the refined pose and the
    hloc-like baseline, their figures) of :func:`seed_answers`' results per seed and :func:`baseline_answers`'
    per test set."""
    seeds, stacked = len(per_seed), {}
    for c in per_seed[0]:
        stacked[c] = {k: (np.stack([s[c][k].position_m for s in per_seed]),
                          np.stack([s[c][k].orientation_deg for s in per_seed]))
                      for k in (GEOMETRIC, RETRIEVED, REFINED, REGRESSION, LOOKUP)}
        for k in (HLOC, LOOKUP16):
            stacked[c][k] = (np.tile(baselines[c][0][k].position_m, (seeds, 1)),
                             np.tile(baselines[c][0][k].orientation_deg, (seeds, 1)))
    lines = [f"| {label} | " + " | ".join(name for _, name in COLUMNS)
             + " | fallback: geometric / retrieval's candidates alone / hloc-like |", "|---" * (len(COLUMNS) + 2) + "|"]
    findings, figures = [], {}
    names = {**dict(COLUMNS), RETRIEVED: "the geometric pose from the retrieval's candidates alone"}
    for c in stacked:
        fell, alone = np.mean([fallen(f[c]) for f in fallbacks]), np.mean([f[RETRIEVED][c] for f in fallbacks])
        lines.append(f"| {c} | " + " | ".join(cell(stacked[c][k]) for k, _ in COLUMNS)
                     + f" | {fell:.2f} / {alone:.2f} / {baselines[c][1]:.2f} |")
        for other in (LOOKUP16, REFINED, HLOC, RETRIEVED):
            line, figures[f"{c}_minus_{other}"] = compare(f"{c}: geometric minus {names[other]}",
                                                          stacked[c][GEOMETRIC], stacked[c][other],
                                                          paired_seeds=True)
            findings.append(line)
    return stacked, lines, findings, figures


def fallen(reasons: Dict[str, float]) -> float:
    """The share of frames that fell back, whatever the reason."""
    return float(sum(reasons.values()))


def cell(errors: Errors) -> str:
    (p, _), (o, _) = mean_std(errors[0]), mean_std(errors[1])
    fine, coarse = within(errors, *FINE)[0], within(errors, *COARSE)[0]
    return f"{p:.3f} m / {o:.2f} deg ({fine:.2f}, {coarse:.2f})"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--world", choices=WORLDS, default="room")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--recipe", choices=RECIPES, default="default",
                        help="whose runs of bench/camera_worlds.py (default: the default's); for a recipe with "
                             "--uncertainty the published covariance's figures follow")
    parser.add_argument("--epochs", type=int, help="the runs' training length (default: the trainer's default)")
    parser.add_argument("--mapping-frames", type=int, default=MAPPING_FRAMES, help="the runs' mapping recording")
    parser.add_argument("--test-frames", type=int, default=TEST_FRAMES,
                        help="frames of each test recording: the same route sampled at another rate, rendered "
                             "where missing at the mapping's width (a count other than the default names its "
                             "section)")
    parser.add_argument("--conditions", nargs="+", choices=CONDITIONS, default=list(CONDITIONS),
                        help="the test days to localize (default: all; same always)")
    args = parser.parse_args()
    conditions = [c for c in CONDITIONS if c == "same" or c in args.conditions]  # in order, once each
    start = time.perf_counter()
    world = world_name(args.world, args.mapping_frames)
    out = Path("bench/runs/worlds") / world
    mapping = SevenScenesDataset(out / "data" / "mapping", "train")
    folders = render(args.world, out / "data", mapping.load_image(0).shape[1], args.mapping_frames, args.test_frames,
                     conditions)
    tests = {c: SevenScenesDataset(folders[c], "test") for c in conditions}
    per_seed, fallbacks, maps, sigmas = [], [], [], {}
    for seed in range(args.seeds):
        run = run_dir(out, args.recipe, args.epochs, seed)
        errors, fell, refiner, splits, built = seed_answers(run, tests, sigmas=sigmas, unseen=unseen_scene(tests))
        per_seed.append(errors)
        fallbacks.append(fell)
        maps.append(built)
        if seed == 0:
            baselines = {c: baseline_answers(refiner, splits, test) for c, test in tests.items()}
            timings = latency(run, tests["same"], out / "geometric_export")
    stacked, lines, findings, figures = answer_table(per_seed, baselines, fallbacks, "condition")
    ratio = {c: float(np.mean(np.median(stacked[c][REFINED][0], 1)
                              / np.maximum(np.median(stacked[c][GEOMETRIC][0], 1), 1e-9))) for c in conditions}
    over_better = {c: over_own_answers(stacked[c]) for c in conditions}
    forward = timings["network alone"]
    recipe = ("" if args.recipe == "default" else f", recipe `{args.recipe}`") + length_title(args.epochs)
    per_thousand = {k: float(np.mean([m[k] / m["frames"] * 1000 for m in maps])) for k in ("build_s", "bytes")}
    denser = f" (the route of the default {TEST_FRAMES}-frame recordings at another frame rate)"
    body = "\n".join([
        f"## Geometric pose on the camera-like world `{world}`{recipe} (`bench/geometric.py`)", "",
        f"Machine: {machine()}  ", f"Command: `{command_line()}`  ",
        f"The {args.recipe} runs of `bench/camera_worlds.py` (seeds {list(range(args.seeds))}), "
        f"{len(tests['same'])} test frames per condition at {tests['same'].load_image(0).shape[1]} px wide"
        f"{'' if args.test_frames == TEST_FRAMES else denser}; each "
        f"map built and calibrated as `eposenet-export` builds it by default. Wall time "
        f"{time.perf_counter() - start:.0f} s.", "",
        "Cells: median position / orientation error, mean over seeds (fraction within 5 cm and 5 deg, fraction "
        "within 0.25 m and 2 deg); the hloc-like baseline and the 16x12 lookup do not depend on the seed.", "",
        *lines, "", "Refined over geometric median position error (mean over seeds): "
        + ", ".join(f"{c} {r:.1f}x" for c, r in ratio.items()), "",
        "Published over the better of the model's own lookup (thumbnail keys) and its regression, median position / "
        "orientation (mean over seeds; issue 35 asks the refined pose's at most 1.05): "
        + ", ".join(f"{c} {p:.2f} / {o:.2f}" for c, (p, o) in over_better.items()), "",
        "Wrong geometric poses, the share of frames that published one off by more than 0.25 m or 5 deg (mean over "
        "seeds): " + ", ".join(f"{c} {np.mean([f[WRONG][c] for f in fallbacks]):.3f}" for c in conditions), "",
        "Differences (first minus second; negative: the geometric pose errs less), 95% intervals paired by seed:",
        "", *findings, "",
        f"Latency of the node's inference path (`PoseEstimator.estimate_rgb`, decoding excepted; seed 0 exported "
        f"to ONNX with `--map`, 2 threads), median of {min(30, len(tests['same']))} frames of `same` at "
        f"{tests['same'].load_image(0).shape[1]} px, interleaved: "
        + ", ".join(f"{k} {v:.1f} ms" for k, v in timings.items())
        + f". With the geometric pose over the network alone: {timings['geometric'] / forward:.2f}x. Against a "
        "network of the trainer's default size, through the node: `bench/node_latency.py`.", "",
        f"Map (mean over seeds): {np.mean([m['keyframes'] for m in maps]):.0f} keyframes of "
        f"{np.mean([m['frames'] for m in maps]):.0f} training frames, {np.mean([m['points'] for m in maps]):.0f} "
        f"points; per 1000 mapping frames {per_thousand['build_s']:.0f} s to build (SIFT and depth, one process) "
        f"and {per_thousand['bytes'] / 1e6:.1f} MB on disk.",
        *([] if not sigmas else [
            "", "The published pose's sigma (the geometric pose's, calibrated on the calibration frames it "
            "localized, where it was accepted; else the refined pose's): the share of test frames inside its balls, "
            f"and how well it tells each condition's frames from those of `same` and of an unseen scene "
            f"({unseen_name(tests)}); means over seeds:", "", *sigma_table(sigmas), "",
            "What robot_localization and AMCL meet in the published (variance-matched) covariance, each frame "
            "scaled by the fit of the answer that went out, at the thresholds the node states (the larger over its "
            "answers): per fused set the squared Mahalanobis distance over d and the share of fixes the gate "
            "rejects at the stated 95% threshold, and at sqrt(chi2_d(0.95)), every seed (0/1/2); the seeds the "
            "node's default limits let through and the share of them inside the seed's 3 sigma (its covariance "
            "wider than the published one; under the published one in parentheses):", "", *ekf_table(sigmas)])])
    print(body)
    name = f"geometric_{world}" + ("" if args.recipe == "default" else f"_{args.recipe}") + (
        f"_e{args.epochs}" if args.epochs else "") + test_tag(args.test_frames) + (
        "" if len(conditions) == len(CONDITIONS) else "_" + "-".join(conditions))
    write_section(name, body)
    save_json(name, {"seeds": args.seeds, "recipe": args.recipe, "sigma": sigmas or None, "intervals": figures,
                     "timings_ms": timings, "fallbacks": fallbacks, "maps": maps, "refined_over_geometric": ratio,
                     "published_over_better_own": over_better,
                     "medians": {c: {k: [mean_std(e[0])[0], mean_std(e[1])[0]] for k, e in stacked[c].items()}
                                 for c in conditions}})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
