"""Build, save and load torch models: training checkpoints, ONNX and TorchScript exports.

escnn adds expanded ``filter`` buffers when a module switches to eval mode, so
state dicts are always taken and loaded in train mode, then the mode is restored.
escnn is imported only to rebuild a checkpoint. For inference, go through
:func:`eposenet_core.runtime.loader.load_pose_model`, which runs ONNX files without torch.
"""
from __future__ import annotations

import json
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Dict, Optional, Tuple

import numpy as np
import torch

from .checkpoint import load_checkpoint
from .devices import parse_device
from .vocabulary import CheckpointError, METADATA_KEY, names_of_outputs, output_names
from .named_outputs import NamedOutputModel
from .preprocessing import Preprocessing
from .retrieval import RETRIEVAL_KEY, RetrievalDatabase
from .uncertainty import checked_calibration

if TYPE_CHECKING:
    from ..models.epose_net import EPoseNet

METADATA_FILE = "eposenet.json"
ONNX_OPSET = 17


def model_state(model: "EPoseNet") -> Dict[str, torch.Tensor]:
    """State dict in train mode (no escnn eval-only buffers), on the CPU."""
    was_training = model.training
    model.train()
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    model.train(was_training)
    return state


def load_model_state(model: "EPoseNet", state: Dict[str, torch.Tensor]) -> None:
    """Load a train-mode state dict, keeping the model's current mode."""
    was_training = model.training
    model.train()
    model.load_state_dict(state)
    model.train(was_training)


def model_from_checkpoint(payload: Dict[str, Any]) -> Tuple["EPoseNet", Preprocessing]:
    """Rebuild the EPoseNet (in eval mode) and its preprocessing from a checkpoint payload."""
    from ..models.epose_net import EPoseNet, ModelConfig

    try:
        config = ModelConfig.from_dict(payload["model_config"])
        model = EPoseNet(config)
        load_model_state(model, payload["model"])
        preprocessing = Preprocessing(**payload["preprocessing"])
    except (KeyError, RuntimeError, TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint does not match the model it describes: {str(exc).splitlines()[0]}") from exc
    return model.eval(), preprocessing


def is_torchscript(path: Path) -> bool:
    """Whether ``path`` is a TorchScript archive (a zip holding compiled code) rather than a checkpoint."""
    try:
        with zipfile.ZipFile(path) as archive:
            return any("/code/" in name for name in archive.namelist())
    except (zipfile.BadZipFile, OSError):
        return False


@dataclass
class TorchPoseModel(NamedOutputModel):
    """A dense torch pose regressor with the preprocessing and metadata it was trained with."""

    module: torch.nn.Module
    preprocessing: Preprocessing
    metadata: Dict[str, Any]
    device: str = "cpu"
    retrieval: Optional[RetrievalDatabase] = None

    @torch.no_grad()
    def run(self, batch: np.ndarray) -> Dict[str, np.ndarray]:
        outputs = [o.cpu().numpy() for o in self.module(torch.as_tensor(batch, dtype=torch.float32,
                                                                        device=self.device))]
        return dict(zip(names_of_outputs(len(outputs)), outputs))


def export_metadata(payload: Dict[str, Any], file_format: str = "checkpoint",
                    retrieval: Optional[RetrievalDatabase] = None) -> Dict[str, Any]:
    """What an exported file records about its model: architecture, input, normalisation, data."""
    config = payload["model_config"]
    return {
        "format": f"eposenet-{file_format}",
        "outputs": output_names(config["uncertainty"]),
        "backbone": config["backbone"],
        "kernels": config["kernels"],
        "group_order": config["group_order"],
        "width": config["width"],
        "mlp_dims": list(config["mlp_dims"]),
        "head": config["head"],
        "normalization": {"mean": list(config["image_mean"]), "std": list(config["image_std"])},
        "preprocessing": payload["preprocessing"],
        "input_size": [payload["preprocessing"]["crop_size"]] * 2,
        "training_data": payload.get("data_summary", {}),
        "epoch": payload.get("epoch"),
        "position_mean": payload.get("position_mean"),
        "position_scale": payload.get("position_scale"),
        "uncertainty": bool(config["uncertainty"]),
        # factors turning exp(log_scale) into per-axis standard deviations, fitted on the validation split
        "uncertainty_calibration": payload.get("uncertainty_calibration"),
        # the retrieval database's size and fitted fusion rule (the data itself is a separate entry)
        "retrieval": None if retrieval is None else {
            "frames": len(retrieval), "keys": retrieval.keys, "fusion": retrieval.fusion.to_dict(),
            **({} if retrieval.rolled_fusion is None else {"rolled_fusion": retrieval.rolled_fusion.to_dict()}),
            **({} if retrieval.widening is None else {"sigma_widening": retrieval.widening.to_dict()})},
    }


def save_torchscript(payload: Dict[str, Any], path: Path,
                     retrieval: Optional[RetrievalDatabase] = None) -> torch.jit.ScriptModule:
    """Export a checkpoint payload to a TorchScript file with its metadata (and retrieval data) inside."""
    model, _ = model_from_checkpoint(payload)
    scripted = torch.jit.script(model.export())
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    extra = {METADATA_FILE: json.dumps(export_metadata(payload, "torchscript", retrieval))}
    if retrieval is not None:
        extra[RETRIEVAL_KEY] = retrieval.to_text()
    torch.jit.save(scripted, str(path), _extra_files=extra)
    return scripted


def export_onnx_graph(dense: torch.nn.Module, side: int, path: Path, uncertainty: bool = False,
                      described: bool = True) -> None:
    """Write the dense network as an ONNX graph (scripted, opset 17, dynamic batch, named outputs;
    ``described``: it has the retrieval outputs, as ``EPoseNet.export()`` gives by default)."""
    names = output_names(uncertainty, described)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # TorchScript's deprecation notes: callers check the export itself
        torch.onnx.export(torch.jit.script(dense), (torch.rand(1, 3, side, side),), str(path), dynamo=False,
                          opset_version=ONNX_OPSET, input_names=["image"], output_names=names,
                          dynamic_axes={name: {0: "batch"} for name in ("image", *names)})


def save_onnx(payload: Dict[str, Any], path: Path, retrieval: Optional[RetrievalDatabase] = None) -> None:
    """Export a checkpoint payload to an ONNX file (dense network, normalisation inside, dynamic batch,
    opset 17) with its metadata as the model's ``eposenet`` metadata entry and, given ``retrieval``, the
    training frames' descriptors as the ``eposenet_retrieval`` entry."""
    import onnx

    model, preprocessing = model_from_checkpoint(payload)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    export_onnx_graph(model.export(), preprocessing.crop_size, path, model.config.uncertainty)
    graph = onnx.load(str(path))
    entries = {METADATA_KEY: json.dumps(export_metadata(payload, "onnx", retrieval))}
    if retrieval is not None:
        entries[RETRIEVAL_KEY] = retrieval.to_text()
    for key, value in entries.items():
        entry = graph.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(graph, str(path))


def load_torch_model(path: Path, device: str = "cpu", allow_torchscript: bool = False,
                     num_threads: int = 0) -> TorchPoseModel:
    """A checkpoint or run folder (its last checkpoint), or an allowed TorchScript file, ready to run.

    Checkpoints are exported on load, so inference always runs the dense network.
    """
    if num_threads:
        torch.set_num_threads(int(num_threads))
    device = str(resolve_device(device))
    path = Path(path)
    if path.is_file() and is_torchscript(path):
        if not allow_torchscript:
            raise CheckpointError(f"{path} is a TorchScript file, which is code that runs when loaded; "
                                  "export an ONNX file instead, or allow TorchScript explicitly for a file you trust")
        extra = {METADATA_FILE: "", RETRIEVAL_KEY: ""}
        try:
            module = torch.jit.load(str(path), map_location=device, _extra_files=extra)
            metadata = json.loads(extra[METADATA_FILE])
            retrieval = RetrievalDatabase.from_text(extra[RETRIEVAL_KEY].decode()) if extra[RETRIEVAL_KEY] else None
        except Exception as exc:
            raise CheckpointError(f"{path}: cannot load exported model: {str(exc).splitlines()[0][:200]}") from exc
        preprocessing = Preprocessing(**metadata["preprocessing"])
    else:
        payload = load_checkpoint(path)
        model, preprocessing = model_from_checkpoint(payload)
        module, metadata, retrieval = model.export(), export_metadata(payload), None
    try:
        checked_calibration(metadata)
    except ValueError as exc:
        raise CheckpointError(f"{path}: {exc}") from exc
    return TorchPoseModel(module.to(device).eval(), preprocessing, metadata, device, retrieval)


def resolve_device(name: str) -> torch.device:
    """'auto' means CUDA when torch has it; a CUDA request without CUDA is a clear error."""
    kind, index = parse_device(name)
    if kind == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if kind == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device '{name}' requested but CUDA is not available on this machine")
    return torch.device(kind, index) if index is not None else torch.device(kind)
