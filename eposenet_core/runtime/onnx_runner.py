"""Run an exported ONNX pose model with onnxruntime: numpy in, numpy out, no torch."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, List, Tuple

import numpy as np

from .devices import parse_device
from .vocabulary import CheckpointError, METADATA_KEY
from .named_outputs import NamedOutputModel
from .preprocessing import Preprocessing
from .retrieval import RETRIEVAL_KEY, RetrievalDatabase
from .uncertainty import checked_calibration


def providers_for(device: str, available: List[str]) -> Tuple[str, List[Any]]:
    """(resolved device, onnxruntime providers) for 'cpu', 'cuda', 'cuda:K' or 'auto'."""
    kind, index = parse_device(device)
    has_cuda = "CUDAExecutionProvider" in available
    if kind == "auto":
        kind = "cuda" if has_cuda else "cpu"
    if kind == "cpu":
        return "cpu", ["CPUExecutionProvider"]
    if not has_cuda:
        raise ValueError(f"device '{device}' requested but this onnxruntime has no CUDA provider "
                         f"(available: {', '.join(available)}); install onnxruntime-gpu")
    resolved = "cuda" if index is None else f"cuda:{index}"
    return resolved, [("CUDAExecutionProvider", {"device_id": index or 0}), "CPUExecutionProvider"]


class OnnxPoseModel(NamedOutputModel):
    """An ``eposenet-export`` ONNX file in an onnxruntime session, with its preprocessing and metadata."""

    def __init__(self, path: Path, device: str = "cpu", num_threads: int = 0):
        import onnxruntime as ort

        self.device, providers = providers_for(device, ort.get_available_providers())
        options = ort.SessionOptions()
        # idle worker threads sleep instead of spinning: on a robot the CPU is shared with DDS and the
        # rest of the stack, and spinning threads take the cycles those need
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        if num_threads:
            options.intra_op_num_threads = int(num_threads)
            options.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(str(path), options, providers=providers)
            entries = self.session.get_modelmeta().custom_metadata_map
            self.metadata: Dict[str, Any] = json.loads(entries[METADATA_KEY])
            self.preprocessing = Preprocessing(**self.metadata["preprocessing"])
        except Exception as exc:  # onnxruntime raises its own types for unreadable files
            raise CheckpointError(f"{path}: cannot load ONNX model: {str(exc).splitlines()[0][:200]}") from exc
        try:
            checked_calibration(self.metadata)
            self.retrieval = RetrievalDatabase.from_text(entries[RETRIEVAL_KEY]) if RETRIEVAL_KEY in entries else None
        except ValueError as exc:
            raise CheckpointError(f"{path}: {exc}; export the model again") from exc
        self.input_name = self.session.get_inputs()[0].name
        self.outputs = [o.name for o in self.session.get_outputs()]

    def run(self, batch: np.ndarray) -> Dict[str, np.ndarray]:
        feed = {self.input_name: np.asarray(batch, np.float32)}
        return dict(zip(self.outputs, self.session.run(self.outputs, feed)))
