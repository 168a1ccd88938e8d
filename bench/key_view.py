"""Benchmark: retrieval keys from the network's crop or from the frame's centred square?

A model's appearance keys are 12x12 thumbnails of what it sees; ``eposenet-export --key-view`` takes
them from the network's input crop (97 of 128 px: files before format 5) or from the resized frame's
largest centred square (the default). For each seed's default run of ``bench/camera_worlds.py`` this
script builds both databases from the checkpoint the export takes (last.ckpt), fits each one's fusion on the run's
validation frames as the export does, and answers every condition's test route with each: the
thumbnail-key lookup alone and the published (refined) pose, beside the regression and the 16x12
lookup a user would write. Differences are square minus crop, paired by seed. Run
``bench/camera_worlds.py --world W`` first: it renders the data and trains the runs.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Dict, List

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from camera_worlds import run_dir  # noqa: E402
from common import save_json  # noqa: E402
from fit_transfer import fusion_text, splits_mode  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402
from retrieval import exported_model, stacked  # noqa: E402
from seed_tables import compare  # noqa: E402
from stats import mean_std  # noqa: E402

from eposenet_core.commands.train import load_splits, run_options  # noqa: E402
from eposenet_core.data.camera_world.worlds import CONDITIONS, WORLDS  # noqa: E402
from eposenet_core.data.datasets.seven_scenes import SevenScenesDataset  # noqa: E402
from eposenet_core.evaluation.baselines import nearest_neighbour_errors  # noqa: E402
from eposenet_core.evaluation.inference import predict_variants_dataset  # noqa: E402
from eposenet_core.evaluation.metrics import PoseErrors  # noqa: E402
from eposenet_core.evaluation.training_descriptors import build_database  # noqa: E402
from eposenet_core.runtime.checkpoint import load_checkpoint  # noqa: E402
from eposenet_core.runtime.named_outputs import LOOKUP, REFINED, REGRESSION  # noqa: E402
from eposenet_core.runtime.retrieval import APPEARANCE, CROP_VIEW, SQUARE_VIEW  # noqa: E402

VIEWS = (CROP_VIEW, SQUARE_VIEW)


def answers(run: Path, tests: Dict[str, SevenScenesDataset]) -> Dict:
    """Per key view: the fitted fusion and, per condition, the errors of the lookup, the refined pose and the
    regression of the checkpoint the export takes from the run folder."""
    model, splits = exported_model(run)
    out: Dict = {}
    for view in VIEWS:
        model.retrieval, _ = build_database(model, splits.train, splits.val, APPEARANCE, key_view=view,
                                            calibration=splits.calibration)
        errors = {}
        for condition, test in tests.items():
            variants = predict_variants_dataset(model, test)
            errors[condition] = {k: PoseErrors.between(variants[k].position, variants[k].quaternion, test.positions,
                                                       test.quaternions) for k in (REFINED, LOOKUP, REGRESSION)}
        out[view] = {"errors": errors, "fusion": model.retrieval.fusion.to_dict()}
    return out


def cell(errors) -> str:
    (p, ps), (o, _) = mean_std(errors[0]), mean_std(errors[1])
    return f"{p:.3f} +/- {ps:.3f} m / {o:.1f} deg"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--world", choices=WORLDS, default="room")
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    out = Path("bench/runs/worlds") / args.world
    runs = [run_dir(out, "default", None, seed) for seed in range(args.seeds)]
    missing = [str(run) for run in runs if not (run / "timing.json").exists()]
    if missing:
        print(f"key_view: no finished run in {', '.join(missing)}; run bench/camera_worlds.py --world "
              f"{args.world} --seeds {args.seeds} first", file=sys.stderr)
        return 1
    train_set = SevenScenesDataset(out / "data" / "mapping", "train")
    tests = {c: SevenScenesDataset(out / "data" / c, "test") for c in CONDITIONS}
    per_run = [answers(run, tests) for run in runs]
    lines = ["| condition | lookup, crop keys | lookup, square keys | published, crop keys | published, square keys "
             "| regression | 16x12 lookup |", "|---|---|---|---|---|---|---|"]
    findings: List[str] = []
    figures: Dict = {}
    for condition, test in tests.items():
        got = {(view, k): stacked([r[view]["errors"][condition][k] for r in per_run])
               for view in VIEWS for k in (REFINED, LOOKUP, REGRESSION)}
        lookup16 = nearest_neighbour_errors(train_set, test)
        lines.append(f"| {condition} | {cell(got[CROP_VIEW, LOOKUP])} | {cell(got[SQUARE_VIEW, LOOKUP])} | "
                     f"{cell(got[CROP_VIEW, REFINED])} | {cell(got[SQUARE_VIEW, REFINED])} | "
                     f"{cell(got[SQUARE_VIEW, REGRESSION])} | {np.median(lookup16.position_m):.3f} m / "
                     f"{np.median(lookup16.orientation_deg):.1f} deg |")
        for answer, label in ((LOOKUP, "thumbnail-key lookup"), (REFINED, "published pose")):
            line, figures[f"{condition}_{answer}"] = compare(
                f"`{condition}`, {label}: square keys minus crop keys", got[SQUARE_VIEW, answer],
                got[CROP_VIEW, answer], paired_seeds=True)
            findings.append(line)
    splits = load_splits(run_options(load_checkpoint(runs[0])))
    fusions = [f"{view} keys: {fusion_text([r[view]['fusion'] for r in per_run])}" for view in VIEWS]
    body = "\n".join([
        f"## Retrieval key view: crop or centred square, world `{args.world}` (`bench/key_view.py`)", "",
        f"Machine: {machine()}  ", f"Command: `{command_line()}`  ",
        f"The exported checkpoints of `bench/camera_worlds.py --world {args.world}` (seeds {list(range(args.seeds))}), "
        f"each with both databases; {len(splits.train)} training and {len(splits.val)} validation frames "
        f"(`{splits_mode(runs[0])}`, where each database's fusion is fitted), "
        f"{len(tests['same'])} test frames per condition.", "",
        "Cells: median error on the test route, mean +/- std over seeds; the 16x12 lookup does not depend on "
        "the seed.", "", *lines, "", "Fusion per seed (neighbours k, temperature T, the lookup's position / "
        "orientation weights): " + "; ".join(fusions), "",
        "Differences (first minus second; negative: square keys err less), paired by seed:", "", *findings])
    print(body)
    name = f"key_view_{args.world}"
    write_section(name, body)
    save_json(name, {"intervals": figures,
                     "fusions": {view: [r[view]["fusion"] for r in per_run] for view in VIEWS}})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
