"""The default-size network with a localization map on a camera-like world, for latency benchmarks.

A robot running the trainer's default model (N=8, width 1, 225-px crops) at 640x480 pays its forward and,
with a map, the geometric stage. Training that model takes hours on 2 cores, so it is left untrained: its
retrieval still works (appearance keys are thumbnails turned upright by the roll phase, which an untrained
equivariant head gives as well), and the stages cost what they cost for a trained one; how often PnP is
reached is reported beside the times. The room world is rendered once under ``bench/runs/latency_world``.
"""
from __future__ import annotations

import time
from concurrent.futures import Future
from pathlib import Path
from typing import Dict, List

import numpy as np
import torch
from camera_worlds import rate_for

from eposenet_core.commands.export import localization_map
from eposenet_core.commands.synth import cli as synth
from eposenet_core.data.datasets.base import held_out_split
from eposenet_core.data.datasets.seven_scenes import SevenScenesDataset
from eposenet_core.evaluation.training_descriptors import build_database
from eposenet_core.models.epose_net import EPoseNet, ModelConfig
from eposenet_core.runtime.localization_map import map_path_for
from eposenet_core.runtime.model_files import TorchPoseModel, export_metadata, model_state, save_onnx
from eposenet_core.runtime.retrieval import APPEARANCE
from eposenet_core.training.trainer import VALIDATION_FRACTION, Splits, default_kernels
from eposenet_ros.pose_estimator import PoseEstimator

WORLD = Path(__file__).resolve().parent / "runs" / "latency_world"
STAGES = ("forward", "retrieval", "SIFT features", "matching and PnP")


def render_world(width: int = 640) -> Dict[str, SevenScenesDataset]:
    """The room world's mapping recording (about 150 frames) and its ``same`` test route (about 40), rendered
    at ``width`` px wide once and kept."""
    folder = WORLD / str(width)
    for split, frames in (("mapping", 150), ("test", 40)):
        out = folder / split
        if not (out / ("TrainSplit.txt" if split == "mapping" else "TestSplit.txt")).exists():
            print(f"rendering the room world's {split} recording at {width} px", flush=True)
            assert synth([str(out), "--world", "room", "--format", "7scenes", "--width", str(width), "--quiet",
                          "--rate", str(rate_for("room", split, frames)), "--splits", split]) == 0
    return {"mapping": SevenScenesDataset(folder / "mapping", split="train"),
            "test": SevenScenesDataset(folder / "test", split="test")}


def default_size_payload() -> dict:
    """An untrained network of the trainer's default size, as a checkpoint payload."""
    torch.manual_seed(0)
    config = ModelConfig(group_order=8, kernels=default_kernels(8))
    return {"model_config": config.to_dict(), "model": model_state(EPoseNet(config)),
            "preprocessing": {"image_size": 256, "crop_size": 225}}


def export_with_map(payload: dict, mapping: SevenScenesDataset, folder: Path) -> Path:
    """``payload`` as ONNX with a retrieval database of the mapping frames (the trainer's validation share
    held out to fit the fusion and calibrate the map) and a localization map beside it, as ``eposenet-export --map``
    writes them."""
    from eposenet_core.runtime.model_files import model_from_checkpoint

    network, preprocessing = model_from_checkpoint(payload)
    dense = TorchPoseModel(network.export(), preprocessing, export_metadata(payload))
    train, val = held_out_split(mapping, VALIDATION_FRACTION)
    dense.retrieval, _ = build_database(dense, train, val, APPEARANCE)
    path = folder / "geometric.onnx"
    save_onnx(payload, path, dense.retrieval)
    print(localization_map(dense, Splits(train, val), None, map_path_for(path)), flush=True)
    return path


def stage_times(model: Path, frames: List[np.ndarray], threads: int) -> Dict[str, float]:
    """Median ms per frame of each stage of the geometric path, run one after another in this process
    (decoding excepted), of the whole path as the estimator runs it (features detected while the network
    runs), and the share of frames that reached an accepted geometric pose."""
    network = PoseEstimator(model, refine=False, num_threads=threads)
    refined = PoseEstimator(model, geometric=None, num_threads=threads)
    geometric = PoseEstimator(model, num_threads=threads)
    refiner = geometric.refiner
    times: Dict[str, List[float]] = {name: [] for name in (*STAGES, "sequential", "estimator")}
    accepted = 0
    for rgb in frames:
        forward = network.estimate_rgb(rgb).inference_s
        with_retrieval = refined.estimate_rgb(rgb).inference_s
        start = time.perf_counter()
        features = Future()
        features.set_result(refiner.features(rgb))
        detected = time.perf_counter()
        batch, views = refined.model.preprocessing.for_inference_with_view(rgb)
        _, retrieved = refined.model.refined_and_frames(batch, views, refiner.settings.retrieved_frames)
        searched = time.perf_counter()
        refiner.solve(rgb, retrieved[0], pending=features)
        solved = time.perf_counter()
        estimate = geometric.estimate_rgb(rgb)
        accepted += estimate.source == "geometric"
        stages = (forward, with_retrieval - forward, detected - start, solved - searched, estimate.inference_s)
        for name, value in zip((*STAGES, "estimator"), stages):
            times[name].append(value)
        times["sequential"].append(with_retrieval + (detected - start) + (solved - searched))
    medians = {name: 1000 * float(np.median(values)) for name, values in times.items()}
    medians["accepted"] = accepted / len(frames)
    return medians
