"""Benchmark: the retrieval-refined pose against the regression, the lookups and the baselines a user would pick.

Every model is trained once per seed under the converged protocol with the
trainer's default validation split (whole held-out loops): the default model,
the same without the head's phase jitter (``--phase-jitter 0``, the trainer's
default recipe before it), and N=1 and ResNet18 at the trainer's defaults.
For each run and
each kind of retrieval key (appearance: the input crop's thumbnail turned
upright by the roll phase, the export default; learned: the network's own
descriptor) the database and the fusion rule are built exactly as
``eposenet-export --retrieval`` builds them (training frames keyed by the
run's last checkpoint, fusion fitted on its validation frames, which the
database does not hold), and each test frame gets the regression and, per key
kind, the lookup of the nearest frame and the refined pose. The test frames follow
trajectories the training never took, with the training roll (+/-10 deg) and
with +/-180 deg roll. The 16x12 thumbnail lookup and the mean pose are beside
every table. Differences are paired by seed and frame where they share
models; a deterministic baseline is repeated over the seeds.
"""
from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_seconds, save_json, seed_runs, start_sweep  # noqa: E402
from models import Model  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402
from seed_tables import compare  # noqa: E402
from stats import mean_std  # noqa: E402

from eposenet_core.evaluation.baselines import baseline_rows, nearest_neighbour_errors  # noqa: E402
from eposenet_core.runtime.checkpoint import load_checkpoint, resolve_checkpoint  # noqa: E402
from eposenet_core.commands.train import load_splits, run_options  # noqa: E402
from eposenet_core.data.datasets.synthetic import SyntheticDataset  # noqa: E402
from eposenet_core.evaluation.inference import predict_variants_dataset  # noqa: E402
from eposenet_core.evaluation.metrics import PoseErrors  # noqa: E402
from eposenet_core.runtime.answer_covariance import answer_fits  # noqa: E402
from eposenet_core.runtime.model_files import load_torch_model  # noqa: E402
from eposenet_core.runtime.named_outputs import LOOKUP, REFINED, REGRESSION  # noqa: E402
from eposenet_core.runtime.retrieval import APPEARANCE, LEARNED  # noqa: E402
from eposenet_core.runtime.uncertainty import CovarianceFit  # noqa: E402
from eposenet_core.runtime.vocabulary import Prediction  # noqa: E402
from eposenet_core.evaluation.training_descriptors import build_database  # noqa: E402

Errors = Tuple[np.ndarray, np.ndarray]
LEARNED_LOOKUP, LEARNED_REFINED = f"{LEARNED}_{LOOKUP}", f"{LEARNED}_{REFINED}"
ANSWERS = {REGRESSION: "regression", LEARNED_LOOKUP: "lookup in its own descriptors",
           LEARNED_REFINED: "refined by its own descriptors", LOOKUP: "lookup in roll-canonical thumbnails",
           REFINED: "retrieval-refined (the export default)"}
ROLLS = (("roll10", "test roll +/-10 deg (as trained)"), ("roll180", "test roll +/-180 deg"))


def models(width: float) -> Dict[str, Model]:
    """The trainer's default model; with 3x3 kernels (the default before e2wrn's 5x5), with and without phase
    jitter (the default before it); and the baselines at the trainer's defaults."""
    return {"n8_eq": Model(8, "equivariant", width),
            "n8_eq_3x3": Model(8, "equivariant", width, kernels="resnet"),
            "n8_eq_pj0": Model(8, "equivariant", width, kernels="resnet", extra=("--phase-jitter", "0"), tag="pj0"),
            "n1": Model(1, "mlp", width), "resnet18": Model(1, "mlp", width, backbone="resnet18")}


HEADLINE = ("n8_eq", "n8_eq_3x3", "n8_eq_pj0")  # trained with --seeds; the baselines with --baseline-seeds


def add_options(parser) -> None:
    parser.add_argument("--baseline-seeds", type=int, default=3,
                        help="seeds of N=1 and ResNet18 (the default model, with either initial weight, takes "
                        "--seeds)")


def exported_model(run: Path, checkpoint_name: Optional[str] = None):
    """The model of the run's checkpoint ``checkpoint_name`` (None: what the run folder means, last.ckpt, as
    ``eposenet-export RUN`` takes it; a protocol names its own, bench/common.py) and the run's splits."""
    checkpoint = resolve_checkpoint(run) if checkpoint_name is None else run / checkpoint_name
    return load_torch_model(checkpoint), load_splits(run_options(load_checkpoint(checkpoint)))


def published_predictions(run: Path, tests: Dict[str, SyntheticDataset]
                          ) -> Tuple[Dict[str, Prediction], Optional[CovarianceFit]]:
    """Per test set, the refined pose of the run's exported checkpoint with the default keys (what the node
    publishes without a map), with its sigma where the model predicts one; and that sigma's covariance fit
    (None without uncertainty)."""
    model, splits = exported_model(run)
    model.retrieval, _ = build_database(model, splits.train, splits.val, APPEARANCE,
                                        calibration=splits.calibration)
    return ({name: predict_variants_dataset(model, test)[REFINED] for name, test in tests.items()},
            answer_fits(model).get(REFINED))  # the fit the node scales the refined sigma by


def run_answers(run: Path, tests: Dict[str, SyntheticDataset], checkpoint_name: Optional[str] = None
                ) -> Tuple[Dict[str, Dict[str, PoseErrors]], Dict]:
    """Per test set, the errors of each answer of the run's checkpoint (``exported_model``'s; both key kinds),
    and the fitted fusion of the default (appearance) keys."""
    model, splits = exported_model(run, checkpoint_name)
    answers: Dict[str, Dict[str, PoseErrors]] = {name: {} for name in tests}
    for keys, prefix in ((LEARNED, f"{LEARNED}_"), (APPEARANCE, "")):
        model.retrieval, report = build_database(model, splits.train, splits.val, keys,
                                                 calibration=splits.calibration)
        for name, test in tests.items():
            for k, p in predict_variants_dataset(model, test).items():
                key = k if k == REGRESSION else prefix + k
                answers[name][key] = PoseErrors.between(p.position, p.quaternion, test.positions, test.quaternions)
    rolled = model.retrieval.rolled_fusion
    return answers, {**model.retrieval.fusion.to_dict(), **report, "rolled": rolled and rolled.to_dict()}


def stacked(per_seed: List[PoseErrors]) -> Errors:
    return np.stack([e.position_m for e in per_seed]), np.stack([e.orientation_deg for e in per_seed])


def refined_errors(out: Path, key: str, seeds: List[int], test: SyntheticDataset, checkpoint_name: str) -> Errors:
    """Errors on ``test`` of the retrieval-refined pose of each seed's run of ``key`` at ``checkpoint_name``
    (the protocol's), the pose a file exported with --retrieval answers (appearance keys)."""
    return stacked([run_answers(out / f"{key}_s{s}", {"test": test}, checkpoint_name)[0]["test"][REFINED]
                    for s in seeds])


def table(rows: List[Tuple[str, Errors]], baselines: Dict[str, Dict[str, float]]) -> str:
    lines = ["| answer | median position [m] | median orientation [deg] | seeds |", "|---|---|---|---|"]
    for name, errors in rows:
        (p, ps), (o, os_) = mean_std(errors[0]), mean_std(errors[1])
        lines.append(f"| {name} | {p:.3f} +/- {ps:.3f} | {o:.2f} +/- {os_:.2f} | {len(errors[0])} |")
    for name, summary in baselines.items():
        lines.append(f"| {name} | {summary['median_position_m']:.3f} | {summary['median_orientation_deg']:.2f} | - |")
    return "\n".join(lines)


def main() -> int:
    args, out, protocol, start = start_sweep(__doc__, add_options)
    chosen = models(protocol.width)
    seeds = {name: list(range(args.seeds if name in HEADLINE else min(args.seeds, args.baseline_seeds)))
             for name in chosen}
    timings: Dict[str, List[Dict]] = {name: [] for name in chosen}
    # the headline models first, each seed of one before the next model; then the baselines seed-major
    for name in HEADLINE:
        timings[name] += seed_runs(out, chosen[name].key, protocol, chosen[name].options, seeds[name], args.resume)
    for seed in range(max(len(s) for s in seeds.values())):
        for name, model in chosen.items():
            if name not in HEADLINE and seed in seeds[name]:
                timings[name] += seed_runs(out, model.key, protocol, model.options, [seed], args.resume)
    train_set = SyntheticDataset(protocol.spec, "train")
    tests = {roll: SyntheticDataset(replace(protocol.spec, test_roll_deg=deg), "test")
             for roll, deg in (("roll10", protocol.spec.test_roll_deg), ("roll180", 180.0))}
    answers: Dict[str, Dict[str, Dict[str, Errors]]] = {}
    fusions: Dict[str, List[Dict]] = {}
    for name, model in chosen.items():
        per_run = [run_answers(out / f"{model.key}_s{s}", tests, protocol.checkpoint) for s in seeds[name]]
        fusions[name] = [fusion for _, fusion in per_run]
        answers[name] = {roll: {k: stacked([a[roll][k] for a, _ in per_run]) for k in ANSWERS} for roll in tests}
    sections, findings, figures, claims_text = [], [], {}, {}
    for roll, about in ROLLS:
        test = tests[roll]
        baselines = dict(baseline_rows(train_set, test))
        thumb = nearest_neighbour_errors(train_set, test)
        rows = [(f"{chosen[n].label}: {ANSWERS[k]}", answers[n][roll][k]) for n in chosen for k in ANSWERS]
        sections += [f"### {about}", "", table(rows, baselines), ""]

        def thumbnails_for(name: str) -> Errors:
            count = len(seeds[name])
            return np.tile(thumb.position_m, (count, 1)), np.tile(thumb.orientation_deg, (count, 1))

        claims = [("n8_eq", REFINED, "thumbnail", None), ("n8_eq", REFINED, "n8_eq", REGRESSION),
                  ("n8_eq", REFINED, "n8_eq", LEARNED_REFINED), ("n8_eq", LOOKUP, "thumbnail", None),
                  ("n8_eq", REGRESSION, "thumbnail", None), ("n8_eq", LEARNED_REFINED, "thumbnail", None),
                  ("resnet18", REFINED, "thumbnail", None), ("n1", REFINED, "thumbnail", None),
                  ("n8_eq", REFINED, "resnet18", REFINED), ("n8_eq", REGRESSION, "n8_eq_3x3", REGRESSION),
                  ("n8_eq", REFINED, "n8_eq_3x3", REFINED), ("n8_eq_3x3", REFINED, "thumbnail", None),
                  ("n8_eq_3x3", REGRESSION, "n8_eq_pj0", REGRESSION), ("n8_eq_3x3", REFINED, "n8_eq_pj0", REFINED),
                  ("n8_eq", REFINED, "n1", REFINED), ("n8_eq", REGRESSION, "n1", REGRESSION)]
        for a, ka, b, kb in claims:
            first = answers[a][roll][ka]
            second = thumbnails_for(a) if b == "thumbnail" else answers[b][roll][kb]
            b_label = "16x12 thumbnail lookup" if b == "thumbnail" else f"{chosen[b].label}: {ANSWERS[kb]}"
            # one run answering two ways, or against a fixed baseline: the seeds pair up
            key = f"{roll}:{a}_{ka}_minus_{b}_{kb or ''}"
            claims_text[key] = f"{about}: {chosen[a].label}: {ANSWERS[ka]} vs {b_label}"
            line, figures[key] = compare(f"{about}: {chosen[a].label}: {ANSWERS[ka]} minus {b_label}", first,
                                         second, paired_seeds=b in (a, "thumbnail"))
            findings.append(line)

    def rule(f: Dict) -> str:
        return f"{f['neighbours']} neighbour(s), weights {f['position_weight']:.1f} / {f['orientation_weight']:.1f}"

    fusion_lines = [f"- {chosen[n].label}: " + "; ".join(
        f"seed {s}: {rule(f)}" + (f" (rolled queries: {rule(f['rolled'])})" if f.get("rolled") else "")
        for s, f in zip(seeds[n], fusions[n])) for n in chosen]
    cpu = cpu_seconds([t for ts in timings.values() for t in ts])
    body = "\n".join([
        "## Retrieval-refined pose (`bench/retrieval.py`)", "",
        f"Machine: {machine()}  ", f"Command: `{command_line()}`  ",
        f"Protocol: {protocol.about}, but validation holds out whole loops (the trainer's default since issue 19). "
        f"Seeds: {seeds}. {len(train_set)} training frames, {len(tests['roll10'])} test frames; trainer settings "
        f"`{' '.join(protocol.settings)}`. Training CPU time {cpu:.0f} s; wall time "
        f"{time.perf_counter() - start:.0f} s.", "",
        "Cells: mean +/- std over seeds of each run's median error (the std is the seed-to-seed spread).", "",
        *sections,
        "Differences (first minus second, negative: the first has the lower error), 95% intervals the wider of a "
        "bootstrap over seeds and frames and a t interval over per-seed medians (paired by seed, with the seeds "
        "resampled together, where one run answers twice or faces the fixed thumbnail baseline; Welch's across "
        "models):", "", *findings, "",
        "Fusion rules fitted on each run's validation frames (neighbours, position / orientation weight; in "
        "brackets the rule of queries rolled past 30 deg from their nearest frame, fitted on the validation "
        "frames rolled):", "",
        *fusion_lines])
    print(body)
    write_section("retrieval", body)
    save_json("retrieval", {"protocol": protocol.name, "seeds": seeds["n8_eq"], "cpu_s": cpu, "intervals": figures,
                            "claims": claims_text,
                            "fusions": fusions, "timings": timings,
                            "means": {n: {roll: {k: [mean_std(v[0])[0], mean_std(v[1])[0], mean_std(v[0])[1]]
                                                 for k, v in answers[n][roll].items()} for roll in tests}
                                      for n in chosen}})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
