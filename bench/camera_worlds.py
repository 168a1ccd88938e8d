"""Benchmark: the default model on a camera-like world, per condition, beside the lookups a user would pick.

``eposenet-synth --world W`` renders the mapping recording and the test route under each condition
(``same``, ``evening``, ``lights_off``, ``moved``, ``people``, ``handheld``) as 7-Scenes folders, at
``--width`` pixels (the trainer resizes to 128 px anyway) and at the frame rates that give about 300
mapping and 120 test frames. The trainer's defaults train on the mapping recording with the sizes a new
user on 2 CPU cores takes (``--image-size 128 --crop-size 97 --width 0.5``) for ``--epochs`` (default: the
trainer's default length). For each seed's run the export's answers are computed as ``eposenet-export``
builds them (last.ckpt; fusion fitted on the validation frames held out of the mapping recording, or on
``--val-data``'s for the val-route recipes): the
retrieval-refined pose the node publishes, its regression, its lookups by learned and by thumbnail keys;
beside them the 16x12 zero-mean unit-norm colour thumbnail lookup and the mean training pose.

``--recipe R`` trains each seed once more with one training option changed (colour jitter, relighting, a weight
average, 3x3 kernels, validation runs spread over the recording, per-frame uncertainty, validation and
calibration on a second walk through the mapped places, ``--val-data``) and sets its
answers beside the default's, per condition, with the difference and its interval: the figures a default is
decided on. A recipe with uncertainty adds its sigma's coverage and AUROC against ``same`` per condition.
``--without-default`` trains the recipe alone and compares it with the per-frame errors the default's
section saved in ``bench/results/camera_world_<world>.json`` (same seeds, same renders), where it saved them.

Renders and runs are kept under ``bench/runs/worlds/<world>``; ``--resume`` reuses the finished ones, so
a run killed half-way resumes where it stopped.
"""
from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from pathlib import Path
from typing import Dict, List, NamedTuple, Optional, Sequence, Tuple

import numpy as np
from scipy.stats import chi2

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS_JSON, cpu_seconds, learning_options, save_json, train  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402
from retrieval import LEARNED_LOOKUP, published_predictions, run_answers, stacked  # noqa: E402
from seed_tables import Errors, compare  # noqa: E402
from stats import mean_std  # noqa: E402

from eposenet_core.commands.synth import cli as synth  # noqa: E402
from eposenet_core.data.camera_world.recording import RecordingSpec, frame_times  # noqa: E402
from eposenet_core.data.camera_world.worlds import CONDITIONS, WORLDS  # noqa: E402
from eposenet_core.data.datasets.seven_scenes import SevenScenesDataset  # noqa: E402
from eposenet_core.evaluation.baselines import nearest_neighbour_errors  # noqa: E402
from eposenet_core.evaluation.metrics import PoseErrors, mean_pose_errors  # noqa: E402
from eposenet_core.runtime.named_outputs import LOOKUP, REFINED, REGRESSION  # noqa: E402
from eposenet_core.runtime.uncertainty import (CHI3_COVERAGE, DEFAULT_LEVEL, PLANAR, CovarianceFit, auroc,  # noqa: E402
                                               chi3_radius, coverage)
from eposenet_ros.localizer_parameters import DEFAULTS as LOCALIZER_DEFAULTS  # noqa: E402
from eposenet_ros.published_covariance import SEED_LEVEL, PublishedCovariance  # noqa: E402

SETTINGS = ("--image-size", "128", "--crop-size", "97", "--width", "0.5", "--workers", "0", "--num-threads", "2")
# one training option changed from the trainer's defaults, by name (docs/training.md); light-jitter is the
# default since 2026-12-23, kept so that its section's command trains what it trained
VALIDATION = "{validation}"  # a recipe's stand-in for the world's validation recording (recipe_options)
RECIPES = {"default": (), "colour-jitter": ("--colour-jitter", "0.3"), "light-jitter": ("--light-jitter", "0.5"),
           "light-jitter-off": ("--light-jitter", "0"), "ema": ("--ema", "0.99"),
           "resnet-kernels": ("--kernels", "resnet"), "segments": ("--val-split", "segments"),
           "uncertainty": ("--uncertainty",), "calibration-off": ("--calibration-frames", "0"),
           "val-route": ("--val-data", VALIDATION),
           "uncertainty-val-route": ("--uncertainty", "--val-data", VALIDATION)}
MAPPING_FRAMES = 300
TEST_FRAMES = 120  # about this many frames per test recording; another count renders folders of its own
# what the retrieval database holds since 2026-12-24 (docs/retrieval.md, "The database"): saved errors say it, so
# that a recipe is not compared with a default measured on another database
DATABASE = "training frames"
VALIDATION_FRAMES = 2 * TEST_FRAMES  # the trainer calibrates on half of a --val-data recording, validates on the rest


def amcl_gaussian(radius: float) -> float:
    """A Gaussian's share with x, y inside the ``radius``-sigma circle and yaw within ``radius`` sigma."""
    return (1.0 - math.exp(-radius ** 2 / 2.0)) * math.erf(radius / math.sqrt(2.0))


# AMCL's test of a seed for Gaussian errors, under the published covariance and under the seed's, widened to
# chi_3's 99% quantile over 3 (published_covariance.seed_sigma)
AMCL_GAUSSIAN, AMCL_SEED_GAUSSIAN = amcl_gaussian(3.0), amcl_gaussian(math.sqrt(chi2.ppf(SEED_LEVEL, 3)))
UNSEEN = "unseen scene"  # another world's frames, for the AUROC of sigma against a scene never trained on
COLUMNS = ((REFINED, "refined (no map)"), (REGRESSION, "regression"), (LEARNED_LOOKUP, "learned-key lookup"),
           (LOOKUP, "thumbnail-key lookup"), ("lookup16x12", "16x12 lookup"), ("mean", "mean pose"))


def rate_for(world: str, split: str, frames: int) -> float:
    """The frame rate that gives a recording about ``frames`` frames."""
    duration = len(frame_times(RecordingSpec(world, split, rate_hz=1.0)))
    return round(frames / duration, 3)


def render(world: str, out: Path, width: int, mapping_frames: int, test_frames: int,
           conditions: Sequence[str] = CONDITIONS, validation: bool = False) -> Dict[str, Path]:
    """7-Scenes folders: ``mapping`` (the training recording), with ``validation`` the world's validation route
    (a training split of its own, for ``--val-data``) and one test folder per condition of ``conditions``,
    every test folder at one frame rate so that the conditions share their poses."""
    folders = {"mapping": out / "mapping"}
    common = ["--world", world, "--format", "7scenes", "--width", str(width), "--quiet"]
    counts = {"mapping": mapping_frames, **({"validation": VALIDATION_FRAMES} if validation else {})}
    for split, frames in counts.items():
        folders[split] = out / split
        if not (folders[split] / "TrainSplit.txt").exists():
            print(f"rendering {world}: {split}", flush=True)
            assert synth([str(folders[split]), *common, "--rate", str(rate_for(world, split, frames)),
                          "--splits", split]) == 0
    test_rate = str(rate_for(world, "test", test_frames))
    for condition in conditions:
        folders[condition] = test_folder(out, condition, test_frames)
        if not (folders[condition] / "TestSplit.txt").exists():
            print(f"rendering {world}: {condition}", flush=True)
            assert synth([str(folders[condition]), *common, "--rate", test_rate, "--condition", condition,
                          "--splits", "test"]) == 0
    return folders


def length_title(epochs: Optional[int]) -> str:
    """What a section's title adds for a training length other than the trainer's default."""
    return f", {epochs} epochs" if epochs else ""


def test_tag(test_frames: int) -> str:
    """What a test folder's and a section's name gain for test recordings of another length than the default."""
    return "" if test_frames == TEST_FRAMES else f"_t{test_frames}"


def test_folder(data: Path, condition: str, test_frames: int) -> Path:
    """Where a condition's test recording of about ``test_frames`` frames lives: the same route sampled more
    densely is another recording, kept beside the default's (``CONDITION_tN``)."""
    return data / f"{condition}{test_tag(test_frames)}"


def world_name(world: str, mapping_frames: int) -> str:
    """Where a world's renders, runs and section live: a mapping recording of another length than the default
    is another data set, kept apart (``WORLD_mN``)."""
    return world if mapping_frames == MAPPING_FRAMES else f"{world}_m{mapping_frames}"


def held_out(validation: Path) -> str:
    """What the trainer holds out of the mapping recording with ``--val-data`` (nothing), in words."""
    frames = len(SevenScenesDataset(validation, "train"))
    return (f"every one trained on; the validation route's {frames} frames validate and calibrate, half each, "
            "as the trainer splits --val-data")


def recipe_options(recipe: str, data: Path) -> Tuple[str, ...]:
    """A recipe's trainer options, its validation recording named by where the world's renders ``data`` live."""
    return tuple(str(data / "validation") if option == VALIDATION else option for option in RECIPES[recipe])


def run_dir(out: Path, recipe: str, epochs: Optional[int], seed: int) -> Path:
    """Where one seed's run of ``recipe`` lives (the default recipe keeps the names of earlier runs)."""
    tag = f"e{epochs}" if epochs else "default"
    return out / (f"n8_eq_{tag}_s{seed}" if recipe == "default" else f"n8_eq_{recipe}_{tag}_s{seed}")


def model_errors(runs: List[Path], tests: Dict[str, SevenScenesDataset]) -> Tuple[Dict[str, Dict[str, Errors]], list]:
    """Per condition, the errors of the model's four answers stacked over the seeds' runs, and each run's fusion."""
    per_run = [run_answers(run, tests) for run in runs]
    errors = {c: {k: stacked([answers[c][k] for answers, _ in per_run]) for k, _ in COLUMNS[:4]} for c in tests}
    return errors, [fusion for _, fusion in per_run]


def add_baselines(errors: Dict[str, Dict[str, Errors]], train_set: SevenScenesDataset,
                  tests: Dict[str, SevenScenesDataset], seeds: int) -> None:
    """The 16x12 lookup and the mean pose per condition, repeated over the seeds (they do not depend on one)."""
    for condition, test in tests.items():
        for name, baseline in (("lookup16x12", nearest_neighbour_errors(train_set, test)),
                               ("mean", mean_pose_errors(train_set.positions, train_set.quaternions,
                                                         test.positions, test.quaternions))):
            errors[condition][name] = (np.tile(baseline.position_m, (seeds, 1)),
                                       np.tile(baseline.orientation_deg, (seeds, 1)))


def saved_default(world: str, seeds: int, trainer: Dict) -> Optional[Dict[str, Dict[str, Errors]]]:
    """The per-frame errors of the refined pose and the regression that the default's section ``world`` (with
    ``_eE`` for a run of E epochs, ``_tN`` for test recordings of about N frames) saved, or None where it saved
    none for ``seeds`` seeds or its runs were trained otherwise than ``trainer`` (:func:`common.learning_options`)
    says today's default trains."""
    path = RESULTS_JSON / f"camera_world_{world}.json"
    section = json.loads(path.read_text()) if path.exists() else {}
    saved = section.get("frames")
    if not saved or len(saved["same"][REFINED][0]) != seeds:
        return None
    if section.get("trainer") != trainer:
        print(f"{path} was trained with other trainer defaults than today's: no comparison with the default "
              "(train it again with --recipe default)", flush=True)
        return None
    if section.get("database") != DATABASE:
        print(f"{path} was measured with the held-out frames in the retrieval database: no comparison with the "
              "default (measure it again: camera_worlds.py --recipe default --resume)", flush=True)
        return None
    return {c: {k: (np.array(p), np.array(o)) for k, (p, o) in answers.items()} for c, answers in saved.items()}


class Published(NamedTuple):
    """What the node sends for frames of quantile sigma [N, 2] (m, rad): the variance-matched sigma
    ``pose_with_covariance`` carries, the 95% thresholds it states per fused set (None where a fit states
    none) and the wider sigma of the seed (eposenet_ros/published_covariance.py)."""

    variance: np.ndarray
    stated: Dict[str, Optional[float]]
    seed: np.ndarray


def ekf_figures(errors: np.ndarray, planar: np.ndarray, sigma: np.ndarray, published: Published) -> Dict[str, float]:
    """What robot_localization and AMCL meet in the covariance the node sends for frames with these error norms
    [N, 2] (m, rad), planar errors [N, 2] (x-y m, yaw rad) and quantile ``sigma`` [N, 2]: per fused set (the 6-D
    pose, and x, y, yaw as ``two_d_mode`` fuses them) the squared Mahalanobis distance over d under the
    variance-matched covariance (1 when variance-matched) and the share of fixes robot_localization's gate
    rejects at the threshold the model states for 95% and at sqrt(chi2_d(0.95)); and the seeds the node's
    default seed limits let through (their share of frames) with the share whose x, y lie inside the seed's
    3-sigma circle and whose yaw lies within 3 sigma (and the same under ``pose_with_covariance``'s sigma)."""
    out: Dict[str, float] = {}
    for name, norms, d in (("pose", errors, 6), (PLANAR, planar, 3)):
        squared = np.sum((norms / published.variance) ** 2, axis=1)
        out[f"{name} squared / d"] = float(np.mean(squared) / d)
        threshold = published.stated.get(name)  # None: a fit from before the planar thresholds
        out[f"{name} threshold"] = float("nan") if threshold is None else threshold  # what docs/node.md says to set
        out[f"{name} rejected"] = float("nan") if threshold is None else float(np.mean(np.sqrt(squared) > threshold))
        out[f"{name} rejected at chi"] = float(np.mean(squared > chi2.ppf(DEFAULT_LEVEL, d)))
    sent = (sigma[:, 0] <= LOCALIZER_DEFAULTS["initialpose_max_position_sigma"]) & (
        sigma[:, 1] <= LOCALIZER_DEFAULTS["initialpose_max_orientation_sigma"])
    out["seeds"] = float(np.mean(sent))
    for key, seed_sigma in (("seeds inside 3 sigma", published.seed),
                            ("seeds inside 3 published sigma", published.variance)):
        inside = np.all(planar[sent] <= 3.0 * seed_sigma[sent], axis=1)
        out[key] = float(np.mean(inside)) if np.any(sent) else float("nan")
    return out


def fit_terms(fit: CovarianceFit, sigma: np.ndarray) -> Published:
    """What the node sends for a refined pose of quantile ``sigma`` under its covariance ``fit``:
    :func:`ekf_figures`' last argument."""
    covariance = PublishedCovariance("variance", {REFINED: fit})
    return Published(covariance.sigma(sigma, REFINED), {name: fit.threshold(name, DEFAULT_LEVEL) for name in
                                                        ("pose", PLANAR)}, covariance.seed_sigma(sigma, REFINED))


def ball_figures(errors: np.ndarray, sigma: np.ndarray) -> Dict[str, float]:
    """Per axis the share of the errors [N, 2] (m, rad) inside the quantile ``sigma``'s 95% ball, of all frames
    and of the third with the lowest sigma (those a seed or a gate keeps)."""
    radius, out = chi3_radius(DEFAULT_LEVEL), {}
    for axis, name in enumerate(("position", "orientation")):
        confident = sigma[:, axis] <= np.quantile(sigma[:, axis], 1 / 3)
        out[f"{name} 95% ball"] = coverage(errors[:, axis], sigma[:, axis], radius)
        out[f"{name} confident third"] = coverage(errors[confident, axis], sigma[confident, axis], radius)
    return out


def add_sigma_figures(figures: Dict[str, list], errors: np.ndarray, planar: np.ndarray, sigma: np.ndarray,
                      published: Published, same_sigma: np.ndarray,
                      unseen_sigma: Optional[np.ndarray]) -> None:
    """Append one run's figures for one condition to ``figures``: per axis the share of the errors [N, 2]
    (m, rad) inside the quantile ``sigma``'s 1, 2 and 3-sigma balls, :func:`ball_figures`, the AUROC with which
    sigma tells these frames from ``same``'s (``same_sigma``) and from an unseen scene's, and
    :func:`ekf_figures` of what the node sends for them, ``published``."""
    for name, value in {**ekf_figures(errors, planar, sigma, published), **ball_figures(errors, sigma)}.items():
        figures.setdefault(name, []).append(value)
    for axis, name in enumerate(("position", "orientation")):
        for k in CHI3_COVERAGE:
            figures.setdefault(f"{name} {k} sigma", []).append(coverage(errors[:, axis], sigma[:, axis], float(k)))
        figures.setdefault(f"{name} AUROC", []).append(auroc(same_sigma[:, axis], sigma[:, axis]))
        if unseen_sigma is not None:
            figures.setdefault(f"{name} AUROC unseen", []).append(auroc(sigma[:, axis], unseen_sigma[:, axis]))


def sigma_figures(runs: List[Path], tests: Dict[str, SevenScenesDataset]) -> Optional[Dict[str, Dict[str, list]]]:
    """Per condition and seed, for runs that predict sigma, :func:`add_sigma_figures` of the refined pose (what
    a file without a map publishes), the unseen scene being another world's frames (a scene the training
    never saw); None for runs without sigma."""
    unseen = unseen_scene(tests)
    figures: Dict[str, Dict[str, list]] = {c: {} for c in tests}
    for run in runs:
        predicted, fit = published_predictions(run, {**tests, **({} if unseen is None else {UNSEEN: unseen})})
        if predicted["same"].sigma is None:
            return None
        for condition, test in tests.items():
            p = predicted[condition]
            e = PoseErrors.between(p.position, p.quaternion, test.positions, test.quaternions)
            errors = np.stack([e.position_m, np.radians(e.orientation_deg)], axis=1)
            add_sigma_figures(figures[condition], errors, e.planar, p.sigma, fit_terms(fit, p.sigma),
                              predicted["same"].sigma, None if unseen is None else predicted[UNSEEN].sigma)
    return figures


def unseen_name(tests: Dict[str, SevenScenesDataset]) -> str:
    unseen = unseen_scene(tests)
    return "none rendered" if unseen is None else f"the `same` test frames of `{unseen.scene.parent.parent.name}`"


def unseen_scene(tests: Dict[str, SevenScenesDataset]) -> Optional[SevenScenesDataset]:
    """Another world's ``same`` test frames, where they are rendered (bench/runs/worlds): a scene the
    training never saw, whose frames a sigma should tell from the test route's."""
    def world(folder: Path) -> str:  # room_m2500/data/same is the room's
        return re.sub(r"_m\d+$", "", folder.parent.parent.name)

    here = world(tests["same"].scene.resolve())
    for folder in sorted(Path("bench/runs/worlds").glob("*/data/same")):
        if world(folder.resolve()) != here and (folder / "TestSplit.txt").exists():
            return SevenScenesDataset(folder, "test")
    return None


def per_seed(values: list) -> str:
    return "/".join(f"{v:.2f}" for v in values)


def ekf_table(figures: Dict[str, Dict[str, list]]) -> List[str]:
    """Rows: nominal and each condition; per fused set the squared distance over d and the rejected shares
    at the stated 95% threshold and at chi's, every seed (seed 0/1/2); the AMCL seeds."""
    chi = {d: float(np.sqrt(chi2.ppf(DEFAULT_LEVEL, d))) for d in (6, 3)}
    lines = ["| condition | 6-D: squared distance / 6 | rejected at the stated 95% threshold (at "
             f"{chi[6]:.2f}) | x, y, yaw: squared distance / 3 | rejected at the stated 95% (at {chi[3]:.2f}) | "
             "AMCL seeds: share of frames, inside the seed's 3 sigma (pose_with_covariance's) |",
             "|---|---|---|---|---|---|"]
    lines.append("| target | 0.7-1.5 every seed | 0.05 +/- 0.03 every seed | 0.7-1.5 | 0.05 +/- 0.03 | "
                 f"-, at least 0.99 (Gaussian errors: {AMCL_SEED_GAUSSIAN:.3f} ({AMCL_GAUSSIAN:.3f})) |")
    for condition, f in figures.items():
        cells = [f"{per_seed(f[f'{name} squared / d'])} | {per_seed(f[f'{name} rejected'])} "
                 f"({per_seed(f[f'{name} rejected at chi'])})" for name in ("pose", PLANAR)]
        lines.append(f"| {condition} | {cells[0]} | {cells[1]} | {per_seed(f['seeds'])}, "
                     f"{per_seed(f['seeds inside 3 sigma'])}"
                     + (f" ({per_seed(f['seeds inside 3 published sigma'])})" if "seeds inside 3 published sigma" in f
                        else "") + " |")
    return lines


def sigma_table(figures: Dict[str, Dict[str, list]]) -> List[str]:
    """Rows: nominal and each condition; per axis the 1/2/3-sigma and 95%-ball coverage and the AUROC against
    ``same`` and against an unseen scene (means over seeds)."""
    lines = ["| condition | position: inside 1 / 2 / 3 sigma, 95% ball (most confident third) | orientation: the "
             "same | AUROC, position / orientation sigma: against `same` (against an unseen scene) |",
             "|---|---|---|---|"]
    level = f"{DEFAULT_LEVEL:.2f}"
    nominal = " / ".join(f"{CHI3_COVERAGE[k]:.2f}" for k in CHI3_COVERAGE) + f", {level} ({level})"
    lines.append(f"| nominal | {nominal} | {nominal} | 0.5 (no shift), 1 (told apart); target against an unseen "
                 "scene: at least 0.9 |")
    for condition, f in figures.items():
        cells = [" / ".join(f"{np.mean(f[f'{axis} {k} sigma']):.2f}" for k in CHI3_COVERAGE)
                 + f", {np.mean(f[f'{axis} 95% ball']):.2f} ({np.mean(f[f'{axis} confident third']):.2f})"
                 for axis in ("position", "orientation")]
        aurocs = " / ".join(f"{np.mean(f[f'{axis} AUROC']):.2f}" for axis in ("position", "orientation"))
        if "position AUROC unseen" in f:
            aurocs += " (" + " / ".join(f"{np.mean(f[f'{axis} AUROC unseen']):.2f}"
                                        for axis in ("position", "orientation")) + ")"
        lines.append(f"| {condition} | {cells[0]} | {cells[1]} | {aurocs} |")
    return lines


def table(errors: Dict[str, Dict[str, Errors]]) -> List[str]:
    header = "| condition | " + " | ".join(label for _, label in COLUMNS) + " |"
    lines = [header, "|---" * (len(COLUMNS) + 1) + "|"]
    for condition in CONDITIONS:
        cells = []
        for key, _ in COLUMNS:
            (p, ps), (o, _) = mean_std(errors[condition][key][0]), mean_std(errors[condition][key][1])
            spread = f" +/- {ps:.3f}" if key in dict(COLUMNS[:4]) else ""
            cells.append(f"{p:.3f}{spread} m / {o:.1f} deg")
        lines.append(f"| {condition} | " + " | ".join(cells) + " |")
    return lines


def findings(errors: Dict[str, Dict[str, Errors]], default: Optional[Dict[str, Dict[str, Errors]]], recipe: str
             ) -> Tuple[List[str], Dict[str, Dict[str, List[float]]]]:
    """Per condition: the published pose against the 16x12 lookup (seed-paired: one baseline), and, for a
    recipe, its published pose and regression against the default's (other trainings: not paired)."""
    lines, figures = [], {}
    for condition in CONDITIONS:
        line, figures[condition] = compare(f"{condition}: refined minus the 16x12 lookup",
                                           errors[condition][REFINED], errors[condition]["lookup16x12"],
                                           paired_seeds=True)
        lines.append(line)
        for key in (REFINED, REGRESSION) if default else ():
            line, figures[f"{condition}_{key}_minus_default"] = compare(
                f"{condition}: {recipe} minus the default, {dict(COLUMNS)[key]}", errors[condition][key],
                default[condition][key])
            lines.append(line)
    return lines, figures


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--world", choices=WORLDS, default="room")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--epochs", type=int, help="training length (default: the trainer's default)")
    parser.add_argument("--recipe", choices=RECIPES, default="default",
                        help="train with this option changed and compare with the default (default: the default)")
    parser.add_argument("--width", type=int, default=320, help="rendered width (default 320x240)")
    parser.add_argument("--mapping-frames", type=int, default=MAPPING_FRAMES,
                        help="frames of the mapping recording (a length other than the default keeps its own "
                             "runs and section: WORLD_mN)")
    parser.add_argument("--test-frames", type=int, default=TEST_FRAMES,
                        help="frames of each test recording, the same route sampled at another rate (a count other "
                             "than the default renders its own folders, CONDITION_tN, and names its section)")
    parser.add_argument("--resume", action="store_true", help="reuse finished renders and runs")
    parser.add_argument("--without-default", action="store_true",
                        help="with --recipe: train the recipe alone and compare it with the default's saved errors")
    args = parser.parse_args()
    start = time.perf_counter()
    world = world_name(args.world, args.mapping_frames)
    out = Path("bench/runs/worlds") / world
    if not args.resume and out.exists():
        import shutil
        shutil.rmtree(out)
    validation = VALIDATION in RECIPES[args.recipe]
    folders = render(args.world, out / "data", args.width, args.mapping_frames, args.test_frames,
                     validation=validation)
    mapping = folders["mapping"]
    length = ("--epochs", str(args.epochs)) if args.epochs else ()
    alone = args.without_default or args.recipe == "default"
    recipes = [args.recipe] if alone else ["default", args.recipe]
    options = {r: recipe_options(r, out / "data") for r in recipes}
    timings = {r: [train(run_dir(out, r, args.epochs, seed), (str(mapping), *SETTINGS, *length, *options[r]),
                         "--seed", str(seed), reuse=args.resume) for seed in range(args.seeds)] for r in recipes}
    train_set = SevenScenesDataset(mapping, "train")
    tests = {c: SevenScenesDataset(folders[c], "test") for c in CONDITIONS}
    errors = {r: model_errors([run_dir(out, r, args.epochs, s) for s in range(args.seeds)], tests) for r in recipes}
    for per_condition, _ in errors.values():
        add_baselines(per_condition, train_set, tests, args.seeds)
    shown, fusions = errors[args.recipe]
    # a run of another length, or test recordings of another length, is a section of its own, as fit_transfer
    # names its sections
    length_tag = (f"_e{args.epochs}" if args.epochs else "") + test_tag(args.test_frames)
    default = None if args.recipe == "default" else (
        saved_default(world + length_tag, args.seeds, learning_options((*SETTINGS, *length)))
        if args.without_default else errors["default"][0])
    lines, figures = findings(shown, default, args.recipe)
    sigmas = sigma_figures([run_dir(out, args.recipe, args.epochs, s) for s in range(args.seeds)], tests) \
        if "--uncertainty" in RECIPES[args.recipe] else None
    recipe_timings = timings[args.recipe]
    cpu = cpu_seconds(recipe_timings)
    trainer = " ".join((*SETTINGS, *options[args.recipe]))
    learned = learning_options((*SETTINGS, *length, *options[args.recipe]))
    name = world + ("" if args.recipe == "default" else f"_{args.recipe}") + length_tag
    changed = " ".join(options[args.recipe])
    title = "the default model" if args.recipe == "default" else f"`{changed}` against the default"
    body = "\n".join([
        f"## Camera-like world `{world}`: {title} per condition{length_title(args.epochs)} (`bench/camera_worlds.py`)",
        "",
        f"Machine: {machine()}  ", f"Command: `{command_line()}`  ",
        f"{len(train_set)} mapping frames ("
        f"{held_out(folders['validation']) if validation else 'the trainer holds out its validation frames'}), "
        f"{len(tests['same'])} test frames of a route the mapping never took, per condition; rendered at "
        f"{args.width} px wide; trainer "
        f"`{trainer}` with {'--epochs ' + str(args.epochs) if args.epochs else 'its default length'} "
        f"(mean {np.mean([t['epochs'] for t in recipe_timings]):.0f} epochs; light jitter "
        f"{learned['light_jitter']:g}, the default since 2026-12-23); "
        f"seeds {list(range(args.seeds))}. "
        f"Training CPU time {cpu:.0f} s, wall time of this run of the script {time.perf_counter() - start:.0f} s.",
        "", "Cells: median position / orientation error, mean over seeds (+/- the seed-to-seed std); the 16x12 "
        "lookup and the mean pose do not depend on the seed.", "", *table(shown), "",
        *([] if default or args.recipe == "default" else [
            f"The default was not trained again (`--without-default`) and its section saved no per-frame errors: "
            f"its figures are in the section of `camera_worlds.py --world {args.world}"
            f"{'' if world == args.world else ' --mapping-frames ' + str(args.mapping_frames)}`.", ""]),
        "Differences (first minus second; negative: the first errs less), 95% intervals as in the retrieval "
        "section:", "", *lines,
        *([] if sigmas is None else [
            "", "The published pose's sigma (widened and calibrated on the held-out frames as the export does): "
            "the share of test frames inside its balls, and how well it tells each condition's frames from those "
            f"of `same` and from those of an unseen scene ({unseen_name(tests)}); means over seeds:", "",
            *sigma_table(sigmas), "", "What robot_localization and AMCL meet in the published (variance-matched) "
            "covariance: per fused set the squared Mahalanobis distance over d and the share of fixes its gate "
            "rejects at the threshold the model states for 95%, and at sqrt(chi2_d(0.95)), every seed (0/1/2); "
            "the seeds the node's default limits (`initialpose_max_*_sigma`) let through, as a share of frames, "
            "and the share of them whose x, y lie inside the seed's 3-sigma circle and yaw within 3 sigma (the seed's "
            "covariance is wider than the published one: eposenet_ros/published_covariance.py; under the published "
            "one in parentheses):", "",
            *ekf_table(sigmas)])])
    print(body)
    write_section(f"camera_world_{name}", body)
    save_json(f"camera_world_{name}", {
        "epochs": args.epochs, "seeds": args.seeds, "recipe": list(options[args.recipe]), "cpu_s": cpu,
        "trainer": learned, "database": DATABASE,
        "intervals": figures, "fusions": fusions, "sigma": sigmas,
        "frames": {c: {k: [np.round(e[k][axis], 4).tolist() for axis in (0, 1)] for k in (REFINED, REGRESSION)}
                   for c, e in shown.items()},
        "means": {c: {k: [mean_std(v[0])[0], mean_std(v[1])[0]] for k, v in e.items()} for c, e in shown.items()}})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
