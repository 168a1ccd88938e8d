"""Benchmark: the rolled rule's similarity floor (docs/retrieval.md, "The fusion rule") against the rule
without it, on runs the floor was chosen on and on runs it was not.

A query rolled past 30 deg from its nearest training frame takes a rule of its own that trusts the lookup
more; at the training roll most such queries are wrong matches, whose neighbour's phase differs because it
is another place. Since the floor, a query takes the rolled rule only if its nearest frame is at least as
similar as the lower quartile of the validation frames' nearest similarities. For each run the export's
database is built twice (with the floor, and without it as before: rule fitted and applied alike), and
every test frame is answered by both: the share of frames that took the rolled rule and the refined pose's
median, mean and 90th-percentile errors, per test roll; differences with 95% intervals paired by seed.

Run sets: the converged protocol's default model (``bench/runs/converged``, shared with bench/retrieval.py and
bench/geometric_fallback.py; trained when missing), on whose test frames the quartile was chosen, and the
room world's default runs of ``bench/camera_worlds.py --world room`` at ``--world-epochs`` (not trained here:
run that first), whose ``same`` and ``handheld`` (roll anywhere in +/-180 deg) routes nothing was chosen on.
"""
from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from camera_worlds import run_dir  # noqa: E402
from common import cpu_seconds, save_json, seed_runs, start_sweep  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402
from retrieval import exported_model, models  # noqa: E402
from seed_tables import compare  # noqa: E402

from eposenet_core.data.datasets.base import PoseDataset  # noqa: E402
from eposenet_core.data.datasets.seven_scenes import SevenScenesDataset  # noqa: E402
from eposenet_core.data.datasets.synthetic import SyntheticDataset  # noqa: E402
from eposenet_core.evaluation.inference import describe_dataset  # noqa: E402
from eposenet_core.evaluation.metrics import PoseErrors  # noqa: E402
from eposenet_core.evaluation.training_descriptors import build_database  # noqa: E402
from eposenet_core.runtime.retrieval import APPEARANCE  # noqa: E402

MODEL = "n8_eq"  # the trainer's default model in bench/retrieval.py
RULES = ("without the floor", "with the floor")


def rule_answers(run: Path, tests: Dict[str, PoseDataset], checkpoint_name: Optional[str] = None
                 ) -> Dict[str, Dict[str, Tuple[PoseErrors, float]]]:
    """Per test set and rule, the refined pose's errors (of ``checkpoint_name``, None: what the run folder
    means) and the share of frames that took the rolled rule."""
    model, splits = exported_model(run, checkpoint_name)
    databases = {rule: build_database(model, splits.train, splits.val, APPEARANCE, floor_quantile=quantile,
                                      calibration=splits.calibration)[0]
                 for rule, quantile in zip(RULES, (None, 0.25))}
    answers: Dict[str, Dict[str, Tuple[PoseErrors, float]]] = {name: {} for name in tests}
    for name, test in tests.items():
        database = databases[RULES[1]]
        regression, keys, phases = describe_dataset(model, test, appearance_offsets=database.query_offsets_deg,
                                                    key_view=database.key_view)
        for rule, database in databases.items():
            refined = database.refine(regression, keys, phases)
            errors = PoseErrors.between(refined.position, refined.quaternion, test.positions, test.quaternions)
            took = database.rolled_queries(keys, phases) if database.rolled_fusion is not None else np.zeros(1)
            answers[name][rule] = errors, float(np.mean(took))
    return answers


def rows(label: str, per_seed: List[Dict[str, Dict[str, Tuple[PoseErrors, float]]]]
         ) -> Tuple[List[str], List[str], Dict[str, Dict[str, List[float]]]]:
    """Table rows, finding lines and intervals of one run set."""
    lines, findings, figures = [], [], {}
    for name in per_seed[0]:
        stacked = {rule: (np.stack([s[name][rule][0].position_m for s in per_seed]),
                          np.stack([s[name][rule][0].orientation_deg for s in per_seed])) for rule in RULES}
        cells = []
        for rule in RULES:
            p, o = stacked[rule]
            share = np.mean([s[name][rule][1] for s in per_seed])
            cells.append(f"{share:.3f} | {np.median(p, axis=1).mean():.3f} m / {np.median(o, axis=1).mean():.2f} deg"
                         f" | {p.mean():.3f} m / {o.mean():.2f} deg | {np.percentile(o, 90, axis=1).mean():.1f} deg")
        lines.append(f"| {label}, {name} | " + " | ".join(cells) + " |")
        line, figures[f"{label} {name}"] = compare(f"{label}, {name}: with the floor minus without",
                                                   stacked[RULES[1]], stacked[RULES[0]], paired_seeds=True)
        findings.append(line)
    return lines, findings, figures


def add_options(parser) -> None:
    parser.add_argument("--world-epochs", type=int,
                        help="training length of the room world's runs (default: the trainer's default length)")


def main() -> int:
    args, out, protocol, start = start_sweep(__doc__, add_options)
    seeds = list(range(args.seeds))
    model = models(protocol.width)[MODEL]
    timings = seed_runs(out, model.key, protocol, model.options, seeds, args.resume)
    synthetic = {f"roll +/-{deg:.0f} deg": SyntheticDataset(replace(protocol.spec, test_roll_deg=deg), "test")
                 for deg in (protocol.spec.test_roll_deg, 180.0)}
    table = ["| run set, test | rolled share, before | median, before | mean, before | p90 orientation, before "
             "| rolled share, floor | median, floor | mean, floor | p90 orientation, floor |", "|---" * 9 + "|"]
    lines, findings, figures = rows("converged (chosen on)",
                                    [rule_answers(out / f"{model.key}_s{s}", synthetic, protocol.checkpoint)
                                     for s in seeds])
    world = Path("bench/runs/worlds/room")
    world_runs = [run_dir(world, "default", args.world_epochs, s) for s in seeds]
    missing = [str(r) for r in world_runs if not (r / "timing.json").exists()]
    if not missing:
        tests = {c: SevenScenesDataset(world / "data" / c, "test") for c in ("same", "handheld")}
        more = rows("room world (not chosen on)", [rule_answers(run, tests) for run in world_runs])
        lines, findings = lines + more[0], findings + more[1]
        figures.update(more[2])
    length = f"--epochs {args.world_epochs}" if args.world_epochs else "its default length"
    body = "\n".join([
        "## The rolled rule's similarity floor (`bench/rolled_rule.py`)", "",
        f"Machine: {machine()}  ", f"Command: `{command_line()}`  ",
        f"The default model ({MODEL}) under the {protocol.about}; seeds {seeds}; and the room world's default runs "
        f"of `bench/camera_worlds.py --world room` trained for {length}"
        + (f" (missing: {', '.join(missing)}, not shown)" if missing else "") + ". Each run's export database "
        f"is built without and with the floor; wall time {time.perf_counter() - start:.0f} s, training CPU time of "
        f"the converged runs {cpu_seconds(timings):.0f} s.", "",
        "Cells: the share of test frames that took the rolled rule, then the refined pose's median, mean and "
        "90th-percentile orientation errors (means over seeds).", "", *table, *lines, "",
        "Differences of the median (negative: the floor errs less), 95% intervals paired by seed:", "", *findings])
    print(body)
    write_section("rolled_rule", body)
    save_json("rolled_rule", {"seeds": seeds, "intervals": figures})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
