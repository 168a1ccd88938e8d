"""Benchmark: implicit augmentation under camera roll.

E-PoseNet (N=8) and the N=1 baseline train on trajectories with little roll
(+/-10 deg) and are tested on trajectories rendered with roll up to +/-10,
+/-45 and +/-180 deg. Errors as a function of the roll angle go to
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
from common import plot_lines, predict, save_json, start_sweep, train  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402

from eposenet_core import geometry  # noqa: E402
from eposenet_core.baselines import baseline_rows  # noqa: E402
from eposenet_core.datasets.synthetic import SyntheticDataset  # noqa: E402
from eposenet_core.metrics import PoseErrors, format_table  # noqa: E402
from eposenet_core.synthetic_scene import SyntheticScene, SyntheticSpec, camera_roll  # noqa: E402

TEST_ROLLS = (10.0, 45.0, 180.0)
BINS = np.arange(0, 181, 20)
BENCH = Path(__file__).resolve().parent


def main() -> int:
    args, out, settings, _, start = start_sweep(__doc__, "roll")
    base = SyntheticSpec(train_frames=800, train_roll_deg=10.0)
    timings = {n: train(out / f"n{n}", settings, "--group-order", str(n), "--train-roll", "10") for n in (8, 1)}
    train_set = SyntheticDataset(base, "train")
    rows, by_roll, results = [], {}, {}
    for roll in TEST_ROLLS:
        spec = SyntheticSpec(train_frames=800, train_roll_deg=10.0, test_roll_deg=roll, test_frames=300)
        test = SyntheticDataset(spec, "test")
        rolls = np.abs(np.degrees([camera_roll(geometry.quaternion_to_matrix(q)) for q in test.quaternions]))
        for n in (8, 1):
            positions, quats = predict(out / f"n{n}", test)
            errors = PoseErrors.between(positions, quats, test.positions, test.quaternions)
            results[(n, roll)] = errors.summary()
            rows.append((f"N={n}, test roll +/-{roll:g}", results[(n, roll)]))
            if roll == 180.0:
                bins = np.digitize(rolls, BINS[1:-1])
                by_roll[n] = [(float(np.median(errors.position_m[bins == b])) if np.any(bins == b) else np.nan,
                               float(np.median(errors.orientation_deg[bins == b])) if np.any(bins == b) else np.nan)
                              for b in range(len(BINS) - 1)]
        if roll == 180.0:
            rows += [(f"{name}, test roll +/-180", s) for name, s in baseline_rows(train_set, test)]
    centres = (BINS[:-1] + BINS[1:]) / 2
    plot_lines(BENCH / "roll_errors.png", centres,
               {f"N={n} position [m]": [p for p, _ in by_roll[n]] for n in (8, 1)} |
               {f"N={n} orientation [deg]/100": [o / 100 for _, o in by_roll[n]] for n in (8, 1)},
               "|camera roll| of the test frame [deg]", "median error", "trained with roll within +/-10 deg")
    # the paper's feature figures, from the trained models, on a larger rendering of a test view
    view = SyntheticScene(base.seed).render(SyntheticSpec(width=256, height=192).intrinsics, test.positions[0],
                                            geometry.quaternion_to_matrix(test.quaternions[0]))
    features = BENCH / "features"
    features.mkdir(exist_ok=True)
    image = out / "view.png"
    cv2.imwrite(str(image), cv2.cvtColor(view, cv2.COLOR_RGB2BGR))
    subprocess.run([sys.executable, "-m", "eposenet_core.features", str(out / "n8"), str(image), "--out",
                    str(features), "--baseline", str(out / "n1"), "--size", "193"], check=True)
    table = format_table(rows)
    verdicts = [f"- test roll +/-{r:g}: N=8 {results[(8, r)]['median_position_m']:.3f} m / "
                f"{results[(8, r)]['median_orientation_deg']:.1f} deg vs N=1 {results[(1, r)]['median_position_m']:.3f}"
                f" m / {results[(1, r)]['median_orientation_deg']:.1f} deg" for r in TEST_ROLLS]
    body = "\n".join([
        "## Implicit augmentation under camera roll (`bench/roll_augmentation.py`)", "", f"Machine: {machine()}  ",
        f"Command: `{command_line()}`  ",
        f"Seed {args.seed}; {len(train_set)} training frames with roll within +/-10 deg, 300 test frames per roll "
        f"range; trainer settings `{' '.join(settings)}`; wall time {time.perf_counter() - start:.0f} s.", "",
        "```", table, "```", "", *verdicts, "", "![errors against roll](roll_errors.png)", "",
        "Feature maps of a test view and of its 90-degree rotation (trained N=8 above, N=1 below), and the "
        "N=8 model's dominant feature orientations (`eposenet-features`):", "",
        "![feature maps](features/feature_maps.png)", "", "![orientation field](features/orientation_field.png)"])
    print(table)
    print("\n".join(verdicts))
    write_section("roll_augmentation", body)
    save_json("roll_augmentation", {f"n{n}_roll{int(r)}": results[(n, r)] for (n, r) in results} |
              {"timings": timings})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
