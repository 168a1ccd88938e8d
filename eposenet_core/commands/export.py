"""``eposenet-export CKPT -o model.onnx``: the dense, escnn-free network in a file a robot can run.

The default is ONNX (graph and weights only, run by onnxruntime without torch;
also what TensorRT and OpenVINO take); ``--format torchscript`` writes a
TorchScript file instead, which is code and loads only where allowed. Either
carries its preprocessing and metadata (group order, head, input size,
normalisation, training data) and, unless ``--no-retrieval``, the training
frames' retrieval keys with the fusion rule fitted on the validation frames,
so the file answers the retrieval-refined pose (docs/retrieval.md). The file is
checked against the checkpoint's own predictions before it is kept: the
largest difference is printed.
"""
from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np
import torch

from ..runtime.checkpoint import load_checkpoint
from .common import run_cli
from ..runtime.model_files import TorchPoseModel, export_metadata, model_from_checkpoint, save_onnx, save_torchscript
from ..runtime.loader import describe_model, load_pose_model
from ..runtime.vocabulary import DESCRIPTOR_OUTPUT, PHASE_OUTPUT, names_of_outputs
from ..runtime.retrieval import APPEARANCE, KEY_KINDS, KEY_VIEWS, LEARNED, SQUARE_VIEW, RetrievalDatabase
from ..evaluation.training_descriptors import build_database
from ..runtime.uncertainty import calibrated_sigma
from .train import load_splits, run_options

LOG = logging.getLogger("eposenet.export")
TOLERANCE = 1e-4
WRITERS = {"onnx": save_onnx, "torchscript": save_torchscript}


def run_database(payload: Dict[str, Any], model, preprocessing, keys: str = APPEARANCE,
                 rolled_rule: bool = True, key_view: str = SQUARE_VIEW) -> RetrievalDatabase:
    """The retrieval database (of ``keys``, with a rule for rolled queries unless ``rolled_rule`` is false) of
    the run behind ``payload``, from the training data it records."""
    if "args" not in payload:
        raise ValueError("this checkpoint does not record its training data, which retrieval needs; export "
                         "with --no-retrieval")
    options = run_options(payload)
    try:
        splits = load_splits(options)
    except (FileNotFoundError, NotADirectoryError) as exc:
        raise FileNotFoundError(f"retrieval needs the run's training data ({options.data}): {exc}; "
                                "export with --no-retrieval, or put the data back") from exc
    dense = TorchPoseModel(model.export(), preprocessing, export_metadata(payload))
    database, _ = build_database(dense, splits.train, splits.val, keys, rolled_rule=rolled_rule, key_view=key_view)
    return database


def descriptor_difference(expected: np.ndarray, got: np.ndarray) -> float:
    """Largest difference of two descriptors relative to their largest magnitude (at least 1): a trained
    model's entries grow to tens, and float32's rounding grows with them."""
    return float(np.abs(expected - got).max()) / max(1.0, float(np.abs(expected).max()))


def largest_difference(model, exported, probe: np.ndarray) -> float:
    """Largest difference between the checkpoint's pose (and sigma, descriptor and phase) and the file's."""
    with torch.no_grad():
        reference = [v.numpy() for v in model(torch.from_numpy(probe))]
        dense = [v.numpy() for v in model.export()(torch.from_numpy(probe))]
    values = exported.run(probe)
    got = exported.regression(values)
    expected = [reference[0], reference[1]]
    if got.sigma is not None:  # the uncertainty output, through the calibration the file carries
        expected.append(calibrated_sigma(reference[2], exported.metadata.get("uncertainty_calibration")))
    diffs = [float(np.abs(e - g).max()) for e, g in zip(expected, got)]
    described = dict(zip(names_of_outputs(len(dense)), dense))
    diffs.append(descriptor_difference(described[DESCRIPTOR_OUTPUT], values[DESCRIPTOR_OUTPUT]))
    turn = described[PHASE_OUTPUT] - values[PHASE_OUTPUT]
    diffs.append(float(np.abs(np.angle(np.exp(1j * turn))).max()))
    return max(diffs)


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="eposenet-export", description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint", type=Path, help="checkpoint file or run folder (its best checkpoint)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="file to write (model.onnx)")
    parser.add_argument("--format", choices=sorted(WRITERS), default="onnx")
    parser.add_argument("--retrieval", action=argparse.BooleanOptionalAction, default=True,
                        help="store the training frames' retrieval keys and a fusion rule fitted on the validation "
                        "frames, so the file answers the retrieval-refined pose (needs the run's training data "
                        "where it was; --no-retrieval writes the regression alone; docs/retrieval.md)")
    parser.add_argument("--retrieval-keys", choices=KEY_KINDS,
                        help="what retrieval compares frames by: 'appearance', the input crop's "
                        "thumbnail turned upright by the roll phase; 'learned', the network's descriptor "
                        "(default: appearance; docs/retrieval.md)")
    parser.add_argument("--rolled-rule", action=argparse.BooleanOptionalAction, default=True,
                        help="for a head with a roll phase, fit a second fusion rule for frames rolled more than "
                        "30 deg from their nearest training frame (more accurate on a camera that rolls; "
                        "--no-rolled-rule keeps one rule, whose tail is a little shorter on a camera that never "
                        "rolls; docs/retrieval.md#the-fusion-rule)")
    parser.add_argument("--key-view", choices=KEY_VIEWS,
                        help="where appearance keys are taken from: 'square', the resized frame's largest centred "
                        "square; 'crop', the network's input crop, as files before format 5 (default: square; "
                        "docs/retrieval.md#keys)")
    args = parser.parse_args(argv)
    if args.key_view is not None and (not args.retrieval or args.retrieval_keys == LEARNED):
        raise ValueError("--key-view chooses where appearance keys come from; it needs --retrieval-keys appearance")
    if args.retrieval_keys is not None and not args.retrieval:
        raise ValueError("--retrieval-keys chooses the retrieval keys; with --no-retrieval there are none")
    if not args.rolled_rule and not args.retrieval:
        raise ValueError("--no-rolled-rule shapes the retrieval fusion; with --no-retrieval there is none")
    payload = load_checkpoint(args.checkpoint)
    model, preprocessing = model_from_checkpoint(payload)
    retrieval = (run_database(payload, model, preprocessing, args.retrieval_keys or APPEARANCE, args.rolled_rule,
                              args.key_view or SQUARE_VIEW) if args.retrieval else None)
    WRITERS[args.format](payload, args.output, retrieval)
    exported = load_pose_model(args.output, allow_torchscript=args.format == "torchscript")
    probe = np.random.default_rng(0).random((2, 3, preprocessing.crop_size, preprocessing.crop_size),
                                            dtype=np.float32)
    diff = largest_difference(model, exported, probe)
    if diff > TOLERANCE:
        args.output.unlink(missing_ok=True)
        raise ValueError(f"exported model differs from the checkpoint by {diff:.2e} (> {TOLERANCE:g}); not written")
    meta = exported.metadata
    refined = "" if retrieval is None else f", retrieval over {len(retrieval)} frames"
    print(f"wrote {args.output} ({args.format}, {describe_model(meta)}, input "
          f"{preprocessing.crop_size} px{refined}, max abs difference to the checkpoint {diff:.1e})")
    print(json.dumps(meta, indent=1))
    return 0


def cli(argv: Optional[List[str]] = None) -> int:
    return run_cli("eposenet-export", main, argv)


if __name__ == "__main__":
    raise SystemExit(cli())
