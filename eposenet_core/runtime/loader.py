"""Load a pose regressor for inference, whatever file it comes in, behind one numpy interface.

- an ONNX file (``eposenet-export``'s default): graph and weights only, run by
  onnxruntime; this path never imports torch or escnn;
- a training checkpoint or run folder: rebuilt with escnn and exported to
  dense torch on load (``weights_only`` loading: no code runs);
- a TorchScript file: only with ``allow_torchscript``, because TorchScript is
  code and loading one runs it.

Every model answers ``predict(batch, views)`` for float32 images [B, 3, S, S]
in [0, 1] (and, where its retrieval keys the frame's centred square, their
key views: ``Preprocessing.for_inference_with_view`` gives both) with a
:class:`Prediction`: positions [B, 3], unit (w, x, y, z)
quaternions [B, 4] and, for models trained with ``--uncertainty``, calibrated
per-frame standard deviations [B, 2] (position [m], orientation [rad]).
"""
from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any, Dict, Optional, Protocol

import numpy as np

from . import threads
from .vocabulary import Prediction
from .preprocessing import Preprocessing

ONNX_FIRST_BYTE = 0x08  # protobuf field 1 (ir_version), varint: how every ONNX ModelProto begins


class PoseModel(Protocol):
    """What the node, replay and evaluation need of a model (see :class:`NamedOutputModel`)."""

    preprocessing: Preprocessing
    metadata: Dict[str, Any]
    device: str
    refine: bool

    def predict(self, batch: np.ndarray, views: Optional[np.ndarray] = None) -> Prediction:
        ...

    def predict_variants(self, batch: np.ndarray, views: Optional[np.ndarray] = None) -> Dict[str, Prediction]:
        ...


def is_onnx(path: Path) -> bool:
    """Whether ``path`` is an ONNX file rather than a torch file (torch files are zip archives)."""
    path = Path(path)
    if not path.is_file() or zipfile.is_zipfile(path):
        return False
    with open(path, "rb") as stream:
        head = stream.read(1)
    return bool(head) and head[0] == ONNX_FIRST_BYTE


def describe_model(metadata: Dict[str, Any]) -> str:
    """One phrase naming a model's architecture from its metadata, e.g. 'escnn N=8, equivariant head'."""
    backbone = metadata.get("backbone", "escnn")
    kernels = ", e2wrn kernels" if metadata.get("kernels", "resnet") != "resnet" else ""
    group = "" if backbone == "resnet18" else f" N={metadata.get('group_order')}"
    uncertainty = ", per-frame uncertainty" if metadata.get("uncertainty") else ""
    return f"{backbone}{group}{kernels}, width {metadata.get('width')}, {metadata.get('head', 'mlp')} head{uncertainty}"


def load_pose_model(path: Path, device: str = "cpu", allow_torchscript: bool = False,
                    num_threads: int = 0) -> PoseModel:
    """The model at ``path`` (ONNX file, checkpoint, run folder, or allowed TorchScript file) on ``device``.

    ``num_threads`` > 0 sets the CPU threads of the runtime that runs it (onnxruntime or torch) and, for the
    whole process, those of image resizing (OpenCV) and of the retrieval search (numpy's BLAS, faiss):
    runtime/threads.py.
    """
    if num_threads:
        threads.limit_cpu_threads(num_threads)
    if is_onnx(path):
        from .onnx_runner import OnnxPoseModel

        return OnnxPoseModel(Path(path), device, num_threads)
    from .model_files import load_torch_model

    return load_torch_model(Path(path), device, allow_torchscript, num_threads)
