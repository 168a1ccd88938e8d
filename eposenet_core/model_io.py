"""Build, save and load models: training checkpoints and exported TorchScript files.

escnn adds expanded ``filter`` buffers when a module switches to eval mode, so
state dicts are always taken and loaded in train mode, then the mode is restored.
escnn is imported only to rebuild a checkpoint: loading an exported file needs
torch alone (the ROS node on a robot runs without escnn).
"""
from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Dict, Tuple

import torch

from .checkpoint import CheckpointError, load_checkpoint
from .preprocessing import Preprocessing

if TYPE_CHECKING:
    from .model import EPoseNet

METADATA_FILE = "eposenet.json"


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
    from .model import EPoseNet, ModelConfig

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
class InferenceModel:
    """A callable pose regressor with the preprocessing and metadata it was trained with."""

    module: torch.nn.Module
    preprocessing: Preprocessing
    metadata: Dict[str, Any]

    @torch.no_grad()
    def __call__(self, batch: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
        return self.module(batch)


def export_metadata(payload: Dict[str, Any]) -> Dict[str, Any]:
    """What an exported file records about its model: architecture, input, normalisation, data."""
    config = payload["model_config"]
    return {
        "format": "eposenet-torchscript",
        "group_order": config["group_order"],
        "width": config["width"],
        "mlp_dims": list(config["mlp_dims"]),
        "head": config.get("head", "mlp"),
        "normalization": {"mean": list(config["image_mean"]), "std": list(config["image_std"])},
        "preprocessing": payload["preprocessing"],
        "input_size": [payload["preprocessing"]["crop_size"]] * 2,
        "training_data": payload.get("data_summary", {}),
        "epoch": payload.get("epoch"),
        "position_mean": payload.get("position_mean"),
        "position_scale": payload.get("position_scale"),
    }


def save_torchscript(payload: Dict[str, Any], path: Path) -> torch.jit.ScriptModule:
    """Export a checkpoint payload to a TorchScript file with its metadata inside."""
    model, _ = model_from_checkpoint(payload)
    scripted = torch.jit.script(model.export())
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.jit.save(scripted, str(path), _extra_files={METADATA_FILE: json.dumps(export_metadata(payload))})
    return scripted


def load_inference_model(path: Path, device: str = "cpu") -> InferenceModel:
    """An exported TorchScript file, a checkpoint, or a run folder (its best checkpoint), ready to run.

    Checkpoints are exported on load, so inference always runs the dense network.
    """
    path = Path(path)
    if path.is_file() and is_torchscript(path):
        extra = {METADATA_FILE: ""}
        try:
            module = torch.jit.load(str(path), map_location=device, _extra_files=extra)
            metadata = json.loads(extra[METADATA_FILE])
        except Exception as exc:
            raise CheckpointError(f"{path}: cannot load exported model: {str(exc).splitlines()[0][:200]}") from exc
        return InferenceModel(module.eval(), Preprocessing(**metadata["preprocessing"]), metadata)
    payload = load_checkpoint(path)
    model, preprocessing = model_from_checkpoint(payload)
    return InferenceModel(model.export().to(device).eval(), preprocessing, export_metadata(payload))
