"""Benchmark: do the choices made on the validation frames transfer to a route the training never took?

The export makes two choices on the run's validation frames: the checkpoint (best.ckpt, the best
validation score) and the fusion rule (neighbours, temperature, the lookup's weights; fitted as
``eposenet-export --retrieval`` fits it). For each seed's default run of ``bench/camera_worlds.py`` this
script sets each choice beside the one a user who could see the test route would make: last.ckpt beside
best.ckpt, and the fusion fitted on the test route itself (in-sample: the most the rule can give) beside
the one fitted on validation; with the test errors of each and the difference, 95% intervals paired by
seed. Run ``bench/camera_worlds.py --world W`` first: it renders the data and trains the runs.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Dict, List

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from camera_worlds import RECIPES, run_dir  # noqa: E402
from common import save_json  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402
from retrieval import stacked  # noqa: E402
from seed_tables import compare  # noqa: E402
from stats import mean_std  # noqa: E402

from eposenet_core.commands.train import load_splits, run_options  # noqa: E402
from eposenet_core.data.camera_world.worlds import CONDITIONS, WORLDS  # noqa: E402
from eposenet_core.data.datasets.seven_scenes import SevenScenesDataset  # noqa: E402
from eposenet_core.evaluation.baselines import nearest_neighbour_errors  # noqa: E402
from eposenet_core.evaluation.inference import describe_dataset, predict_variants_dataset  # noqa: E402
from eposenet_core.evaluation.metrics import PoseErrors  # noqa: E402
from eposenet_core.evaluation.training_descriptors import build_database  # noqa: E402
from eposenet_core.runtime.checkpoint import load_checkpoint  # noqa: E402
from eposenet_core.runtime.model_files import load_torch_model  # noqa: E402
from eposenet_core.runtime.named_outputs import LOOKUP, REFINED, REGRESSION  # noqa: E402
from eposenet_core.runtime.retrieval import APPEARANCE, fit_fusion  # noqa: E402

# (row key, what the published pose is made of)
CHOICES = (("best_val", "best.ckpt, fusion fitted on validation (what the export ships)"),
           ("best_test", "best.ckpt, fusion fitted on the test route"),
           ("last_val", "last.ckpt, fusion fitted on validation"),
           ("last_test", "last.ckpt, fusion fitted on the test route"))


def answers(run: Path, test: SevenScenesDataset) -> Dict[str, Dict]:
    """Per checkpoint and fusion choice, the test errors of the published pose (and, per checkpoint, of the
    regression and the thumbnail-key lookup), and the fusion each choice took."""
    splits = load_splits(run_options(load_checkpoint(run / "best.ckpt")))
    out: Dict[str, Dict] = {}
    for checkpoint in ("best", "last"):
        model = load_torch_model(run / f"{checkpoint}.ckpt")
        model.retrieval, _ = build_database(model, splits.train, splits.val, APPEARANCE,
                                            calibration=splits.calibration)
        database = model.retrieval
        regression, keys, phases = describe_dataset(model, test, appearance_offsets=database.query_offsets_deg)
        on_test, _ = fit_fusion(database, regression, keys, phases, test.positions, test.quaternions)
        for fitted, fusion in (("val", database.fusion), ("test", on_test)):
            database.fusion = fusion
            variants = predict_variants_dataset(model, test)
            errors = {k: PoseErrors.between(variants[k].position, variants[k].quaternion, test.positions,
                                            test.quaternions) for k in (REFINED, REGRESSION, LOOKUP)}
            out[f"{checkpoint}_{fitted}"] = {"errors": errors, "fusion": fusion.to_dict()}
    return out


def fusion_text(fusions: List[Dict]) -> str:
    """The fusion each seed took: neighbours k, temperature T, the lookup's position / orientation weights."""
    return "; ".join(f"k{f['neighbours']} T{f['temperature']:g} w{f['position_weight']:.1f}/"
                     f"{f['orientation_weight']:.1f}" for f in fusions)


def splits_mode(run: Path) -> str:
    """The run's --val-split as the trainer resolved it for this data."""
    return run_options(load_checkpoint(run / "best.ckpt")).val_split


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--world", choices=WORLDS, default="room")
    parser.add_argument("--condition", choices=CONDITIONS, default="same")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--recipe", choices=RECIPES, default="default", help="whose runs (default: the default's)")
    args = parser.parse_args()
    out = Path("bench/runs/worlds") / args.world
    runs = [run_dir(out, args.recipe, None, seed) for seed in range(args.seeds)]
    missing = [str(run) for run in runs if not (run / "timing.json").exists()]
    if missing:
        print(f"fit_transfer: no finished run in {', '.join(missing)}; run bench/camera_worlds.py --world "
              f"{args.world} --seeds {args.seeds} --recipe {args.recipe} first", file=sys.stderr)
        return 1
    test = SevenScenesDataset(out / "data" / args.condition, "test")
    train_set = SevenScenesDataset(out / "data" / "mapping", "train")
    per_run = [answers(run, test) for run in runs]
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
    lines.append(f"| 16x12 grey lookup | {np.median(lookup16.position_m):.3f} m / "
                 f"{np.median(lookup16.orientation_deg):.1f} deg | | | |")
    findings, figures = [], {}
    for a, b, claim in (("best_val", "best_test", "fusion fitted on validation minus fitted on the test route"),
                        ("best_val", "last_val", "best.ckpt minus last.ckpt, fusion fitted on validation")):
        line, figures[f"{a}_minus_{b}"] = compare(claim, published[a], published[b], paired_seeds=True)
        findings.append(line)
    splits = load_splits(run_options(load_checkpoint(runs[0] / "best.ckpt")))
    body = "\n".join([
        f"## Do the export's choices transfer to a new route? World `{args.world}`, condition `{args.condition}`, "
        f"recipe `{args.recipe}` (`bench/fit_transfer.py`)", "", f"Machine: {machine()}  ",
        f"Command: `{command_line()}`  ",
        f"The runs of `bench/camera_worlds.py --world {args.world} --recipe {args.recipe}` (seeds "
        f"{list(range(args.seeds))}); {len(splits.train)} training and {len(splits.val)} validation frames "
        f"(`--val-split {splits_mode(runs[0])}`), "
        f"{len(test)} test frames. A fusion fitted on the test route is fitted and scored on the same frames: "
        "the most any rule could give, not a figure a user can reach.", "",
        "Cells: median error on the test route, mean +/- std over seeds.", "", *lines, "",
        "The cost of each choice (first minus second; positive: the shipped choice errs more), published pose, "
        "paired by seed:", "", *findings])
    print(body)
    name = f"fit_transfer_{args.world}_{args.condition}" + ("" if args.recipe == "default" else f"_{args.recipe}")
    write_section(name, body)
    save_json(name, {
        "intervals": figures, "fusions": {key: [r[key]["fusion"] for r in per_run] for key, _ in CHOICES},
        "means": {key: [mean_std(v[0])[0], mean_std(v[1])[0]] for key, v in published.items()}})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
