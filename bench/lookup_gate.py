"""Benchmark: the lookup gate (docs/retrieval.md, "The lookup gate") against the fusion without it, per
camera-like world and condition, on the runs of ``bench/camera_worlds.py``.

A query on the plain rule whose looked-up orientation lies more than LOOKUP_GATE_DEG from its regressed one
takes the answer its rule trusts more alone (the regression where the rule weighs the lookup's orientation at
most 0.5). For each run the export's database is built twice, with the gate and without it, and every test
frame of each condition is answered by both: the published pose's median errors, the share of frames past the
gate, and beside them the run's regression and
the 16x12 zero-mean unit-norm lookup; differences with 95% intervals paired by seed. The gate was chosen on
the room world's default-length runs; worlds trained after it (``--worlds``) are the check on data it was not
chosen on. Nothing is trained here: run bench/camera_worlds.py for each world first (a world whose runs are
missing is named and left out).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from camera_worlds import run_dir  # noqa: E402
from common import save_json  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402
from retrieval import exported_model, stacked  # noqa: E402
from seed_tables import Errors, compare  # noqa: E402

from eposenet_core.data.camera_world.worlds import CONDITIONS  # noqa: E402
from eposenet_core.data.datasets.seven_scenes import SevenScenesDataset  # noqa: E402
from eposenet_core.evaluation.baselines import nearest_neighbour_errors  # noqa: E402
from eposenet_core.evaluation.inference import describe_dataset  # noqa: E402
from eposenet_core.evaluation.metrics import PoseErrors  # noqa: E402
from eposenet_core.evaluation.training_descriptors import build_database  # noqa: E402
from eposenet_core.runtime.retrieval import APPEARANCE, LOOKUP_GATE_DEG, NO_GATE_DEG  # noqa: E402

WORLDS_DIR = Path("bench/runs/worlds")
GATES = {"without the gate": NO_GATE_DEG, "with the gate": LOOKUP_GATE_DEG}
ANSWERS = (*GATES, "regression")


def gate_answers(run: Path, tests: Dict[str, SevenScenesDataset]) -> Dict[str, Dict[str, Tuple[PoseErrors, float]]]:
    """Per condition and answer, the errors and (for the gated pose) the share of frames past the gate."""
    model, splits = exported_model(run)
    databases = {name: build_database(model, splits.train, splits.val, APPEARANCE, calibration=splits.calibration,
                                      lookup_gate_deg=gate)[0] for name, gate in GATES.items()}
    answers: Dict[str, Dict[str, Tuple[PoseErrors, float]]] = {}
    for condition, test in tests.items():
        any_database = databases["with the gate"]
        regression, keys, phases = describe_dataset(model, test, appearance_offsets=any_database.query_offsets_deg,
                                                    key_view=any_database.key_view)
        answers[condition] = {"regression": (PoseErrors.between(regression.position, regression.quaternion,
                                                                test.positions, test.quaternions), 0.0)}
        for name, database in databases.items():
            refined = database.refine(regression, keys, phases)
            rules, which = database.looked_up(keys, phases, regression=regression)[3:]
            plain_rules = 1 if database.rolled_fusion is None else 2  # the gate's rule follows them
            gated = float(np.mean(which == plain_rules)) if len(rules) > plain_rules else 0.0
            answers[condition][name] = (PoseErrors.between(refined.position, refined.quaternion, test.positions,
                                                           test.quaternions), gated)
    return answers


def world_rows(world: str, epochs: Optional[int], seeds: List[int]) -> Tuple[List[str], List[str], Dict, str]:
    """Table rows, finding lines and intervals of one world's runs; or a note of what is missing."""
    out = WORLDS_DIR / world
    runs = [run_dir(out, "default", epochs, s) for s in seeds]
    missing = [str(r) for r in runs if not (r / "timing.json").exists()]
    if missing:
        return [], [], {}, f"`{world}`: runs missing ({', '.join(missing)}), not shown"
    tests = {c: SevenScenesDataset(out / "data" / c, "test") for c in CONDITIONS}
    train_set = SevenScenesDataset(out / "data" / "mapping", "train")
    per_seed = []
    for run in runs:
        print(f"answering with and without the gate: {run}", flush=True)
        per_seed.append(gate_answers(run, tests))
    lines, findings, figures = [], [], {}
    for condition, test in tests.items():
        errors: Dict[str, Errors] = {a: stacked([s[condition][a][0] for s in per_seed]) for a in ANSWERS}
        lookup = nearest_neighbour_errors(train_set, test)
        cells = [f"{np.median(errors[a][0], axis=1).mean():.3f} m / {np.median(errors[a][1], axis=1).mean():.1f} deg"
                 for a in ANSWERS]
        gated = np.mean([s[condition]["with the gate"][1] for s in per_seed])
        lines.append(f"| `{world}` {condition} | {' | '.join(cells)} | {gated:.2f} | "
                     f"{np.median(lookup.position_m):.3f} m / {np.median(lookup.orientation_deg):.1f} deg |")
        line, figures[f"{world} {condition}"] = compare(
            f"`{world}` {condition}: with the gate minus without", errors["with the gate"],
            errors["without the gate"], paired_seeds=True)
        findings.append(line)
    return lines, findings, figures, ""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--worlds", nargs="+", default=["room", "apartment"],
                        help="worlds whose bench/camera_worlds.py runs to answer (default: room apartment)")
    parser.add_argument("--epochs", type=int, help="the runs' training length (default: the trainer's default)")
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    start, seeds = time.perf_counter(), list(range(args.seeds))
    table = ["| world, condition | published, without the gate | published, with the gate | regression | share "
             "gated | 16x12 lookup |", "|---|---|---|---|---|---|"]
    findings, figures, notes = [], {}, []
    for world in args.worlds:
        lines, found, intervals, note = world_rows(world, args.epochs, seeds)
        table += lines
        findings += found
        figures.update(intervals)
        notes += [note] if note else []
    length = f"--epochs {args.epochs}" if args.epochs else "the trainer's default length"
    name = "lookup_gate" + (f"_e{args.epochs}" if args.epochs else "")
    body = "\n".join([
        f"## The lookup gate, {length} (`bench/lookup_gate.py`)", "",
        f"Machine: {machine()}  ", f"Command: `{command_line()}`  ",
        f"The default runs of `bench/camera_worlds.py` trained for {length}, seeds {seeds}; each run's export "
        f"database built without the gate and with it ({LOOKUP_GATE_DEG:g} deg); "
        f"wall time {time.perf_counter() - start:.0f} s." + (" " + "; ".join(notes) + "." if notes else ""), "",
        "Cells: median position / orientation error, mean over seeds; the share of test frames past the gate; "
        "the 16x12 lookup does not depend on the seed.", "", *table, "",
        "Differences of the median (negative: the gate errs less), 95% intervals paired by seed:", "", *findings])
    print(body)
    write_section(name, body)
    save_json(name, {"seeds": seeds, "epochs": args.epochs, "gate_deg": LOOKUP_GATE_DEG, "intervals": figures})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
