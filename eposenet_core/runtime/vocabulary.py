"""The vocabulary every model runner shares, importable without torch: a Prediction and the names of an
exported network's outputs and metadata."""
from __future__ import annotations

from typing import List, NamedTuple, Optional

import numpy as np

METADATA_KEY = "eposenet"  # the ONNX metadata entry (JSON) describing the model
POSE_OUTPUTS = ("position", "quaternion")
UNCERTAINTY_OUTPUT = "log_scale"  # models trained with --uncertainty: per-frame (s_t, s_q)
DESCRIPTOR_OUTPUT = "descriptor"  # retrieval descriptor, see runtime/retrieval.py
PHASE_OUTPUT = "roll_phase"


class Prediction(NamedTuple):
    """A batch of poses, with per-frame standard deviations when the model predicts them."""

    position: np.ndarray
    quaternion: np.ndarray
    sigma: Optional[np.ndarray] = None


def output_names(uncertainty: bool, described: bool = True) -> List[str]:
    """Named outputs of an exported network: position, quaternion, log_scale (with uncertainty), then the
    retrieval descriptor and roll phase (``described``; files exported before retrieval lack them)."""
    return [*POSE_OUTPUTS, *([UNCERTAINTY_OUTPUT] if uncertainty else []),
            *([DESCRIPTOR_OUTPUT, PHASE_OUTPUT] if described else [])]


def names_of_outputs(count: int) -> List[str]:
    """The names of a network's ``count`` outputs (2 to 5), for files whose metadata does not list them."""
    if not 2 <= count <= 5:
        raise ValueError(f"a pose network has 2 to 5 outputs, not {count}")
    return output_names(uncertainty=count in (3, 5), described=count >= 4)


class CheckpointError(RuntimeError):
    """A model file (checkpoint, ONNX or TorchScript) that is missing, truncated, tampered with,
    of another kind, or not allowed."""
