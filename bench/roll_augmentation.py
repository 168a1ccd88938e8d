"""Benchmark: camera roll the training data never showed.

Every model trains on the synthetic room with roll within +/-10 deg and is
tested on cameras rendered with roll within +/-10, 45, 90 and 180 deg:
the paper's MLP head (N=1 and N=8), the classical N=1 taught roll by data
(``--roll-augment 180``), and the roll-equivariant head (N=8 and N=4), beside
the mean-pose and nearest-neighbour baselines. Each model trains once per
seed with the same data and budget; figures are mean +/- std over seeds of
the median errors, and comparisons carry 95% bootstrap intervals over seeds
and test frames (bench/stats.py). Errors against the roll angle go to
bench/roll_errors.png; the trained models' feature maps and orientation
fields (eposenet-features) to bench/features/.
"""
from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_seconds, plot_lines, predict, save_json, start_sweep, train  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402
from stats import difference, interval_text, mean_std, ratio, verdict  # noqa: E402

from eposenet_core import geometry  # noqa: E402
from eposenet_core.evaluation.baselines import baseline_rows  # noqa: E402
from eposenet_core.data.datasets.synthetic import SyntheticDataset  # noqa: E402
from eposenet_core.evaluation.metrics import PoseErrors  # noqa: E402
from eposenet_core.data.synthetic_scene import SyntheticScene, SyntheticSpec, camera_roll  # noqa: E402

TEST_ROLLS = (10.0, 45.0, 90.0, 180.0)
TEST_FRAMES = 300
BINS = np.arange(0, 181, 20)
BENCH = Path(__file__).resolve().parent
# (key, table name, trainer options); the image is resized to the crop height, so the centre crop's
# centre is the principal point and rotating the crop is exactly a camera roll.
MODELS = (
    ("n1_mlp", "N=1 mlp", ["--group-order", "1", "--head", "mlp"]),
    ("n1_mlp_aug", "N=1 mlp, --roll-augment 180", ["--group-order", "1", "--head", "mlp", "--roll-augment", "180"]),
    ("n8_mlp", "N=8 mlp", ["--group-order", "8", "--head", "mlp"]),
    ("n8_eq", "N=8 equivariant", ["--group-order", "8", "--head", "equivariant"]),
    ("n4_eq", "N=4 equivariant", ["--group-order", "4", "--head", "equivariant"]),
)


def options(parser) -> None:
    parser.add_argument("--timing-epochs", type=int, default=2,
                        help="epochs of the back-to-back timing run of each model (seed 0) that gives images/s")


def test_sets():
    return {roll: SyntheticDataset(SyntheticSpec(train_frames=800, train_roll_deg=10.0, test_roll_deg=roll,
                                                 test_frames=TEST_FRAMES), "test") for roll in TEST_ROLLS}


def errors_table(errors, baselines, timings, rates) -> str:
    header = "| model | " + " | ".join(f"+/-{r:g} deg: m, deg" for r in TEST_ROLLS) + \
        " | training s (mean of seeds) | training images/s (timing run) |"
    lines = [header, "|---" * (len(TEST_ROLLS) + 3) + "|"]
    for key, name, _ in MODELS:
        cells = []
        for roll in TEST_ROLLS:
            (p, ps), (o, os_) = mean_std(errors[key][roll][0]), mean_std(errors[key][roll][1])
            cells.append(f"{p:.3f} +/- {ps:.3f}, {o:.1f} +/- {os_:.1f}")
        train_s = np.mean([t["train_s"] for t in timings[key]])
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {train_s:.0f} | {rates[key]:.0f} |")
    for name in baselines[TEST_ROLLS[0]]:
        cells = [f"{baselines[r][name]['median_position_m']:.3f}, {baselines[r][name]['median_orientation_deg']:.1f}"
                 for r in TEST_ROLLS]
        lines.append(f"| {name} | " + " | ".join(cells) + " | - | - |")
    return "\n".join(lines)


def main() -> int:
    args, out, protocol, start = start_sweep(__doc__, options, default_protocol="short", runs="roll")
    settings = [*protocol.settings, "--train-roll", "10", "--image-size", "65"]
    seeds = list(range(args.seeds))
    timings = {key: [train(out / f"{key}_s{s}", settings, *extra, "--seed", str(s), reuse=args.resume)
                     for s in seeds] for key, _, extra in MODELS}
    train_set, tests = SyntheticDataset(SyntheticSpec(train_frames=800, train_roll_deg=10.0), "train"), test_sets()
    errors = {}  # key -> roll -> (position [seeds, frames], orientation [seeds, frames])
    for key, _, _ in MODELS:
        errors[key] = {}
        for roll, test in tests.items():
            per_seed = [PoseErrors.between(*predict(out / f"{key}_s{s}", test)[:2], test.positions, test.quaternions)
                        for s in seeds]
            errors[key][roll] = (np.stack([e.position_m for e in per_seed]),
                                 np.stack([e.orientation_deg for e in per_seed]))
    baselines = {roll: dict(baseline_rows(train_set, test)) for roll, test in tests.items()}
    # the sweep's own wall times share the machine with whatever else ran; these short runs, back to back
    # on their own, give the comparable training speed of each model
    rates = {key: train(out / f"timing_{key}", [*settings, "--epochs", str(args.timing_epochs)], *extra,
                        "--seed", "0", reuse=args.resume)["images_per_s"] for key, _, extra in MODELS}
    table = errors_table(errors, baselines, timings, rates)

    aug, findings, figures = errors["n1_mlp_aug"], [], {}
    for key, name, mlp_key in (("n8_eq", "N=8 equivariant", "n8_mlp"), ("n4_eq", "N=4 equivariant", None)):
        eq = errors[key]
        for axis, unit, what in ((0, " m", "position"), (1, " deg", "orientation")):
            r = ratio(eq[180.0][axis], eq[10.0][axis], paired_seeds=True)  # the same models at two rolls
            figures[f"{key}_{what}_ratio_180_10"] = r
            findings.append(f"- {name}, {what} at +/-180 over its own +/-10: {r[0]:.2f}x [95% {r[1]:.2f}, "
                            f"{r[2]:.2f}]; target <= 1.2x: {verdict(r[1], r[2], 1.2)}")
        for axis, unit, what in ((0, " m", "position"), (1, " deg", "orientation")):
            d = difference(eq[180.0][axis], aug[180.0][axis])
            figures[f"{key}_minus_n1_aug_{what}_180"] = d
            findings.append(f"- +/-180, {name} minus N=1 with roll augmentation, {what}: "
                            f"{interval_text(*d, unit)}; target below: {verdict(d[1], d[2])}")
        if mlp_key is None:
            continue
        for axis, unit, what in ((0, " m", "position"), (1, " deg", "orientation")):
            d = difference(eq[10.0][axis], errors[mlp_key][10.0][axis])
            figures[f"{key}_minus_{mlp_key}_{what}_10"] = d
            findings.append(f"- +/-10 (the training range), {name} minus N=8 mlp, {what}: "
                            f"{interval_text(*d, unit)} ({verdict(d[1], d[2])} that the equivariant head is "
                            f"better; 'contradicted' would mean it costs accuracy)")

    rolls = np.abs(np.degrees([camera_roll(geometry.quaternion_to_matrix(q)) for q in tests[180.0].quaternions]))
    bins = np.digitize(rolls, BINS[1:-1])
    centres = (BINS[:-1] + BINS[1:]) / 2
    for axis, path, label in ((0, "roll_errors.png", "median position error [m]"),
                              (1, "roll_errors_deg.png", "median orientation error [deg]")):
        series = {name: [float(np.median(errors[key][180.0][axis][:, bins == b])) if np.any(bins == b) else np.nan
                         for b in range(len(BINS) - 1)] for key, name, _ in MODELS}
        plot_lines(BENCH / path, centres, series, "|camera roll| of the test frame [deg]", label,
                   f"trained with roll within +/-10 deg ({len(seeds)} seeds pooled)")

    # the paper's feature figures, from seed 0's N=8 equivariant and N=1 models, on a larger test view
    test = tests[180.0]
    view = SyntheticScene(test.spec.seed).render(SyntheticSpec(width=256, height=192).intrinsics, test.positions[0],
                                                 geometry.quaternion_to_matrix(test.quaternions[0]))
    features = BENCH / "features"
    features.mkdir(exist_ok=True)
    image = out / "view.png"
    cv2.imwrite(str(image), cv2.cvtColor(view, cv2.COLOR_RGB2BGR))
    subprocess.run([sys.executable, "-m", "eposenet_core.commands.features", str(out / "n8_eq_s0"), str(image), "--out",
                    str(features), "--baseline", str(out / "n1_mlp_s0"), "--size", "193"], check=True)
    total_train = cpu_seconds([t for ts in timings.values() for t in ts])
    body = "\n".join([
        "## Camera roll beyond the training data (`bench/roll_augmentation.py`)", "", f"Machine: {machine()}  ",
        f"Command: `{command_line()}`  ",
        f"Seeds {seeds} per model; {len(train_set)} training frames with roll within +/-10 deg, {TEST_FRAMES} test "
        f"frames per roll range (rendered, roll uniform within the range); trainer settings `{' '.join(settings)}`; "
        f"total training CPU time {total_train:.0f} s, wall time {time.perf_counter() - start:.0f} s.", "",
        "Cells: mean +/- std over seeds of the median position [m] and orientation [deg] errors (last checkpoints). "
        "Training s: the sweep's runs, which may have shared the CPU with other work; images/s: a "
        f"{args.timing_epochs}-epoch run of each model, back to back, alone.",
        "", table, "", *findings, "",
        "Intervals: for differences, the wider of a 95% bootstrap over seeds and test frames (frames paired "
        "within a test set) and Welch's t over the per-seed medians; for ratios, the bootstrap.", "",
        "![position error against roll](roll_errors.png) ![orientation error against roll](roll_errors_deg.png)", "",
        "Feature maps of a test view and of its 90-degree rotation (trained N=8 equivariant above, N=1 below), and "
        "the N=8 model's dominant feature orientations (`eposenet-features`):", "",
        "![feature maps](features/feature_maps.png)", "", "![orientation field](features/orientation_field.png)"])
    print(table)
    print("\n".join(findings))
    write_section("roll_augmentation", body)
    summary = {f"{key}_roll{int(r)}": {"median_position_m": mean_std(errors[key][r][0])[0],
                                       "median_orientation_deg": mean_std(errors[key][r][1])[0]}
               for key, _, _ in MODELS for r in TEST_ROLLS}
    save_json("roll_augmentation", summary | {"intervals": figures, "seeds": seeds, "timings": timings,
                                              "images_per_s": rates})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
