"""``eposenet-eval MODEL [DATA] --out DIR``: errors of a model on a dataset, as a table, files and plots.

MODEL is a checkpoint, a run folder (its last checkpoint) or an exported
model; DATA is any dataset format (default: the synthetic scene). The table
shows the regressed pose and, for a model file with retrieval data, the
lookup in the file's retrieval keys and the refined pose (the node's
answer); with a localization map beside the file, the geometric pose (the
node's answer then); when the training split is available, the mean-training-pose and
thumbnail-lookup baselines are beside them.
"""
from __future__ import annotations

import argparse
import logging
from collections import Counter
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np

from ..evaluation.baselines import baseline_rows
from .common import add_dataset_arguments, dataset_options, run_cli
from ..data.datasets import PoseDataset, detect_format, open_dataset
from ..runtime.devices import DEVICE_HELP
from ..evaluation.geometric_inference import geometric_dataset
from ..evaluation.inference import predict_variants_dataset
from ..runtime.geometric_pose import GEOMETRIC, refiner_for
from ..evaluation.metrics import PoseErrors, format_table
from ..runtime.named_outputs import LOOKUP, REFINED, REGRESSION
from ..runtime.loader import load_pose_model
from ..evaluation.reports import write_report

LOG = logging.getLogger("eposenet.eval")


VARIANT_NAMES = {REGRESSION: "E-PoseNet regression", LOOKUP: "retrieval lookup",
                 REFINED: "E-PoseNet retrieval-refined", GEOMETRIC: "geometric (PnP; else refined)"}


def evaluation_rows(variants: Dict[str, PoseErrors], dataset: PoseDataset,
                    train: Optional[PoseDataset]) -> List[Tuple[str, Dict[str, float]]]:
    """Table rows: the model's answers (regression, and with retrieval data the lookup and the refined pose)
    and, when the training split is available, the mean-pose and thumbnail-lookup baselines."""
    rows = [(VARIANT_NAMES[name], errors.summary()) for name, errors in variants.items()]
    if train is not None and len(train):
        rows += baseline_rows(train, dataset)
    return rows


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="eposenet-eval", description=__doc__.split("\n\n")[0])
    parser.add_argument("model", type=Path, help="ONNX file (eposenet-export), checkpoint or run folder")
    parser.add_argument("data", nargs="?", type=Path, help="dataset path; omit for the synthetic scene")
    parser.add_argument("--split", choices=["train", "test"], default="test")
    parser.add_argument("--out", type=Path, required=True, help="folder for summary.json, errors.csv and plots")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--train-data", type=Path, help="training data for the baselines (default: DATA's training "
                        "split; a bag has none, so give the training bag)")
    parser.add_argument("--device", default="cpu", help=DEVICE_HELP)
    parser.add_argument("--allow-torchscript", action="store_true",
                        help="also load TorchScript files; they are code, so only for files you trust")
    parser.add_argument("--geometric", action=argparse.BooleanOptionalAction, default=True,
                        help="with a localization map beside the model file, score the geometric pose as the "
                        "model's answer, as the node publishes it (docs/geometric.md)")
    add_dataset_arguments(parser)
    args = parser.parse_args(argv)
    model = load_pose_model(args.model, args.device, args.allow_torchscript)
    options = dataset_options(args)
    dataset = open_dataset(args.data, args.split, options)
    if args.train_data is not None:
        train = open_dataset(args.train_data, "train", options)
    else:
        train = open_dataset(args.data, "train", options) if detect_format(args.data) != "bag" else None
    LOG.info("evaluating %s on %d frames", args.model, len(dataset))
    refiner = refiner_for(args.model, model) if args.geometric else None
    geometric = {}
    if refiner is None:
        predictions = predict_variants_dataset(model, dataset, args.batch_size)
    else:
        LOG.info("localizing geometrically against %d map keyframes", len(refiner.map))
        predictions, outcomes = geometric_dataset(model, refiner, dataset, batch_size=args.batch_size)
        sources = Counter(outcome.source for outcome in outcomes)
        geometric = {"geometric": {"published_geometric": sources.pop(GEOMETRIC, 0) / len(outcomes),
                                   "fallbacks": dict(sources)}}
    # what the node publishes
    answer = GEOMETRIC if GEOMETRIC in predictions else REFINED if REFINED in predictions else REGRESSION
    positions, quats, sigma = predictions[answer]
    variants = {name: PoseErrors.between(p.position, p.quaternion, dataset.positions, dataset.quaternions)
                for name, p in predictions.items()}
    rows = evaluation_rows(variants, dataset, train)
    summary = {**variants[answer].summary(), "answer": answer,
               "variants": {name: errors.summary() for name, errors in variants.items()},
               "baselines": dict(rows[len(variants):]), **geometric}
    if summary["baselines"]:
        summary["mean_pose_baseline"] = summary["baselines"]["mean training pose"]
    if sigma is not None and np.isfinite(sigma).any():  # geometric frames of a model without uncertainty
        summary["median_position_sigma_m"] = float(np.nanmedian(sigma[:, 0]))
        summary["median_orientation_sigma_deg"] = float(np.degrees(np.nanmedian(sigma[:, 1])))
    write_report(args.out, variants[answer], positions, dataset.positions, summary, dataset.stamps_ns,
                 title=f"{args.model.name} on {dataset.summary().get('format')} {args.split}", sigma=sigma,
                 quaternions=quats, quaternions_gt=dataset.quaternions)
    print(format_table(rows))
    print(f"wrote {args.out / 'summary.json'}, errors.csv, trajectory.png, error_cdf.png, estimate.tum and "
          "ground_truth.tum")
    return 0


def cli(argv: Optional[List[str]] = None) -> int:
    return run_cli("eposenet-eval", main, argv)


if __name__ == "__main__":
    raise SystemExit(cli())
