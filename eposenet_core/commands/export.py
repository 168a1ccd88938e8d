"""``eposenet-export CKPT -o model.onnx``: the dense, escnn-free network in a file a robot can run.

The default is ONNX (graph and weights only, run by onnxruntime without torch;
also what TensorRT and OpenVINO take); ``--format torchscript`` writes a
TorchScript file instead, which is code and loads only where allowed. Either
carries its preprocessing and metadata (group order, head, input size,
normalisation, training data) and, unless ``--no-retrieval``, the training
frames' retrieval keys with the fusion rule fitted on the validation frames,
so the file answers the retrieval-refined pose (docs/retrieval.md), and, wherever the
camera's intrinsics are known, a localization map beside it for the geometric pose
(docs/geometric.md; ``--no-map`` leaves it out).
The file is checked against the checkpoint's own predictions before it is kept: the
largest difference is printed.
"""
from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np
import torch

from ..runtime.checkpoint import load_checkpoint
from .common import run_cli
from ..runtime.model_files import TorchPoseModel, export_metadata, model_from_checkpoint, save_onnx, save_torchscript
from ..runtime.loader import describe_model, load_pose_model
from ..runtime.vocabulary import DESCRIPTOR_OUTPUT, PHASE_OUTPUT, names_of_outputs
from ..runtime.retrieval import (APPEARANCE, DEFAULT_FUSION_WEIGHTS, FUSION_WEIGHTS, KEY_KINDS, KEY_VIEWS,
                                 LEARNED, LOOKUP_GATE_DEG, NO_GATE_DEG, SQUARE_VIEW)
from ..evaluation.training_descriptors import build_database
from ..evaluation.geometric_inference import calibrate_map
from ..evaluation.map_building import PLACEMENTS, build_map
from ..data.camera_calibration import dataset_intrinsics
from ..data.datasets.bag import BagDataset
from ..data.datasets.base import PoseDataset, SubsetDataset
from ..runtime.geometric_pose import GeometricRefiner
from ..runtime.intrinsics import CameraIntrinsics
from ..runtime.localization_map import map_path_for
from ..runtime.uncertainty import calibrated_sigma
from .train import load_splits, run_options

LOG = logging.getLogger("eposenet.export")
TOLERANCE = 1e-4
WRITERS = {"onnx": save_onnx, "torchscript": save_torchscript}


def run_database(payload: Dict[str, Any], model, preprocessing, keys: str = APPEARANCE,
                 rolled_rule: bool = True, key_view: str = SQUARE_VIEW,
                 fusion_weights: str = DEFAULT_FUSION_WEIGHTS, sigma_bins: int = 1,
                 lookup_gate_deg: float = LOOKUP_GATE_DEG) -> Tuple[TorchPoseModel, Any]:
    """The dense model of the run behind ``payload`` with its retrieval database (of ``keys``, with a rule for
    rolled queries unless ``rolled_rule`` is false, weights by ``fusion_weights``, the refined sigma calibrated
    in ``sigma_bins`` bins, the lookup gated at ``lookup_gate_deg``), and the run's splits it was built from."""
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
    dense.retrieval, _ = build_database(dense, splits.train, splits.val, keys, rolled_rule=rolled_rule,
                                        key_view=key_view, calibration=splits.calibration,
                                        fusion_weights=fusion_weights, sigma_bins=sigma_bins,
                                        lookup_gate_deg=lookup_gate_deg)
    return dense, splits


def depth_from_topic(dataset: PoseDataset, topic: str) -> None:
    """Give the bag behind ``dataset`` (a split of it) its depth images from ``topic``."""
    while isinstance(dataset, SubsetDataset):
        dataset = dataset.base
    if not isinstance(dataset, BagDataset):
        raise ValueError(f"--depth-topic reads depth images from a bag; this run's data is "
                         f"{dataset.summary()['format']}")
    dataset.use_depth(topic)


def localization_map(dense: TorchPoseModel, splits, intrinsics: Optional[List[float]], path: Path,
                     placement: str = "auto") -> str:
    """Build the run's localization map, fit its calibration on the calibration frames (the validation frames
    where the run holds none out), write it to ``path``; one line saying what it holds and what they measured."""
    camera = dataset_intrinsics(splits.train)
    size = splits.train.load_image(0).shape
    if intrinsics is not None:
        fx, fy, cx, cy = intrinsics
        camera = CameraIntrinsics(size[1], size[0], fx, fy, cx, cy)
    if camera is None:
        raise ValueError("--map needs the camera's intrinsics: this data records none (a 7-Scenes folder may "
                         "carry camera_info.yaml); give --intrinsics FX FY CX CY")
    database = dense.retrieval
    lmap = build_map(splits.train, database.positions, database.quaternions, camera, placement=placement)
    refiner = GeometricRefiner(lmap)
    report = calibrate_map(dense, refiner, splits.calibrating)
    lmap.save(path)
    held_out = "validation" if splits.calibration is None else "calibration"
    measured = (f"{held_out}: {report['accepted']} of {report['frames']} frames localized geometrically"
                + (f", median {report['geometric_position_m']:.3f} m / {report['geometric_orientation_deg']:.2f} deg"
                   if "geometric_position_m" in report else ""))
    return (f"wrote {path} ({len(lmap)} keyframes, {len(lmap.points)} points by {lmap.metadata['placement']}; "
            f"{measured})")


def map_wanted(asked: Optional[bool], train: Optional[PoseDataset], intrinsics: Optional[List[float]]
               ) -> Tuple[bool, str]:
    """Whether to write a map (``asked``: --map, --no-map or None for the default; ``train``: the run's training
    frames, None without retrieval) and, where the default writes none, why: the map needs the camera's
    intrinsics, and an explicit --map that lacks them fails in :func:`localization_map`."""
    if asked is not None or train is None:
        return bool(asked) and train is not None, ""
    if intrinsics is not None:
        return True, ""
    try:
        recorded = dataset_intrinsics(train)
    except ValueError as exc:  # a camera model the map cannot use: said, and the export goes on without one
        return False, str(exc)
    return recorded is not None, "" if recorded is not None else "this data records no camera intrinsics"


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
    parser.add_argument("checkpoint", type=Path, help="checkpoint file or run folder (its last checkpoint)")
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
    parser.add_argument("--fusion-weights", choices=FUSION_WEIGHTS,
                        help="how the lookup's weights are fitted on the validation frames: 'correlated', the "
                        "least-squares weight of the regression's and the lookup's error vectors, which gives the "
                        "lookup nothing where it errs the regression's way and no less; 'independent', the "
                        "inverse-variance weight of two independent estimates from their median errors, the "
                        "default until 2026-12-23 (default: correlated; docs/retrieval.md#the-fusion-rule)")
    parser.add_argument("--lookup-gate", type=float, metavar="DEG",
                        help="a frame whose looked-up orientation lies more than DEG from its regressed one is "
                        "answered by the one of the two the fusion trusts more, alone (the regression where the "
                        "fitted rule weighs the lookup's orientation at most 0.5), as one of them is then a gross "
                        "error; 180 fuses every frame, as files before 2026-12-24 (default: "
                        f"{LOOKUP_GATE_DEG:g}; docs/retrieval.md#the-lookup-gate)")
    parser.add_argument("--sigma-bins", type=int, metavar="N",
                        help="for a model with --uncertainty, calibrate the refined pose's sigma with a factor per "
                        "N bins of equal frame counts of its uncalibrated value (Mondrian conformal), so that the "
                        "most confident frames, those a gate or an AMCL seed keeps, are covered as stated and not "
                        "only all frames on average; each bin needs 19 calibration frames (default: 1, one factor; "
                        "docs/node.md#sigma-bins)")
    parser.add_argument("--key-view", choices=KEY_VIEWS,
                        help="where appearance keys are taken from: 'square', the resized frame's largest centred "
                        "square; 'crop', the network's input crop, as files before format 5 (default: square; "
                        "docs/retrieval.md#keys)")
    parser.add_argument("--map", action=argparse.BooleanOptionalAction,
                        help="write a localization map beside the file (model.onnx -> model.map.npz): SIFT "
                        "features of keyframes of the training data with their 3-D points, from depth where the "
                        "data has it registered; the node, eval and replay then answer the geometric pose "
                        "(default: a map wherever the camera's intrinsics are known: a bag's camera_info, a "
                        "7-Scenes folder, --intrinsics; --no-map writes none; docs/geometric.md#the-default)")
    parser.add_argument("--intrinsics", type=float, nargs=4, metavar=("FX", "FY", "CX", "CY"),
                        help="the mapping camera's intrinsics [px, OpenCV's convention], for data that records "
                        "none (default: camera_info.yaml beside a 7-Scenes folder, or 7-Scenes' published values)")
    parser.add_argument("--map-points", choices=PLACEMENTS, default="auto",
                        help="how the map's features are placed in 3-D: through the data's depth images, or "
                        "triangulated between neighbouring training frames (auto: depth where the data has it "
                        "registered to its colour images: a bag's --depth-topic, eposenet-synth's 7-Scenes folders "
                        "with camera_info.yaml; Microsoft's 7-Scenes, whose Kinect depth is not registered, is "
                        "triangulated; docs/geometric.md)")
    parser.add_argument("--depth-topic", help="for a run trained on a bag: its depth image topic, registered to the "
                        "colour image (16UC1 mm or 32FC1 m, e.g. a RealSense's /camera/aligned_depth_to_color/"
                        "image_raw); the map's points are then placed by depth")
    args = parser.parse_args(argv)
    if args.key_view is not None and (not args.retrieval or args.retrieval_keys == LEARNED):
        raise ValueError("--key-view chooses where appearance keys come from; it needs --retrieval-keys appearance")
    if args.retrieval_keys is not None and not args.retrieval:
        raise ValueError("--retrieval-keys chooses the retrieval keys; with --no-retrieval there are none")
    if args.fusion_weights is not None and not args.retrieval:
        raise ValueError("--fusion-weights shapes the retrieval fusion; with --no-retrieval there is none")
    if args.sigma_bins is not None and (not args.retrieval or args.sigma_bins < 1):
        raise ValueError(f"--sigma-bins must be 1 or more, not {args.sigma_bins}" if args.retrieval else
                         "--sigma-bins calibrates the retrieval-refined sigma; with --no-retrieval there is none")
    if args.lookup_gate is not None and (not args.retrieval or not 0.0 < args.lookup_gate <= NO_GATE_DEG):
        raise ValueError(f"--lookup-gate must lie in (0, {NO_GATE_DEG:g}] deg, not {args.lookup_gate:g}"
                         if args.retrieval else
                         "--lookup-gate shapes the retrieval fusion; with --no-retrieval there is none")
    if not args.rolled_rule and not args.retrieval:
        raise ValueError("--no-rolled-rule shapes the retrieval fusion; with --no-retrieval there is none")
    payload = load_checkpoint(args.checkpoint)
    model, preprocessing = model_from_checkpoint(payload)
    if (args.sigma_bins or 1) > 1 and not payload["model_config"]["uncertainty"]:  # said before the keying
        raise ValueError("--sigma-bins calibrates the refined pose's sigma; this model predicts none (train it with "
                         "--uncertainty)")
    if args.map and not args.retrieval:
        raise ValueError("--map finds its keyframes through the retrieval; it needs --retrieval")
    if (args.intrinsics is not None or args.map_points != "auto" or args.depth_topic) and (
            args.map is False or not args.retrieval):
        raise ValueError("--intrinsics, --map-points and --depth-topic describe the localization map; they need "
                         "a map (not --no-map, not --no-retrieval)")
    dense, splits = (run_database(payload, model, preprocessing, args.retrieval_keys or APPEARANCE, args.rolled_rule,
                                  args.key_view or SQUARE_VIEW, args.fusion_weights or DEFAULT_FUSION_WEIGHTS,
                                  args.sigma_bins or 1,
                                  LOOKUP_GATE_DEG if args.lookup_gate is None else args.lookup_gate)
                     if args.retrieval else (None, None))
    retrieval = None if dense is None else dense.retrieval
    if args.depth_topic:
        depth_from_topic(splits.train, args.depth_topic)
    map_path = map_path_for(args.output)
    mapped, why_not = map_wanted(args.map, splits.train if args.retrieval else None, args.intrinsics)
    if not mapped:
        map_path.unlink(missing_ok=True)  # an older export's map would not fit this file's retrieval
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
    if mapped:
        print(localization_map(dense, splits, args.intrinsics, map_path, args.map_points))
    elif why_not:
        print(f"no localization map: {why_not}, so the file answers the refined pose (give --intrinsics FX FY CX CY "
              "for a map; docs/geometric.md#the-default)")
    print(json.dumps(meta, indent=1))
    return 0


def cli(argv: Optional[List[str]] = None) -> int:
    return run_cli("eposenet-export", main, argv)


if __name__ == "__main__":
    raise SystemExit(cli())
