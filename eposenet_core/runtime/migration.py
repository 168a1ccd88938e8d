"""The one upgrade path for checkpoints written by earlier versions of eposenet.

:func:`~eposenet_core.runtime.checkpoint.load_checkpoint` passes every payload
through :func:`migrate`, so the rest of the code reads only the current
schema. Version 1 grew option by option; what a version-1 file may lack, and
what it means when it does:

- ``model_config`` without ``head``, ``backbone``, ``kernels``, ``uncertainty``:
  the paper's MLP head on the escnn backbone with 3x3 kernels, no uncertainty;
- ``args`` without ``head``, ``backbone``, ``kernels``: the model config's;
  without ``val_split``: the tail of each recording was held out;
  without ``val_fraction`` (and no ``--val-data``): the run was validated on
  the test split, so its validation rows cannot choose best.ckpt any more;
- rows of ``log`` without ``val_score`` (made before model selection weighed
  both errors): such rows choose no best either;
- ``scheduler`` saved by torch's CosineAnnealingLR: today's closed-form
  LambdaLR takes over at its epoch;
- no ``uncertainty_calibration``: none was fitted.

Version 2 had one way to calibrate per-frame sigmas, maximum likelihood: its
``args`` get ``calibration: ml`` (a resumed run keeps calibrating as it did)
and its calibration the ``method`` it was fitted with.

Version 3 had no phase jitter: its ``args`` get ``phase_jitter: 0`` (what it trained with), so a resumed
run goes on without it and a benchmark does not take it for a run of today's default.

Version 4 had no calibration split: its ``args`` get ``calibration_frames: 0``, so reopening its data (export,
benchmarks) keeps the training frames it trained on and calibrates on its validation frames, as it did.

Version 5 had no light jitter: its ``args`` get ``light_jitter: 0`` (what it trained with).

Each step that changes how a resumed run behaves leaves a sentence in
``payload["migrated"]``, which ``eposenet-train --resume`` logs.
"""
from __future__ import annotations

import math
from typing import Any, Dict, List

CHECKPOINT_VERSION = 6
SCORE_KEY = "val_score"  # the selection score of a log row (training/selection.py)
_MODEL_DEFAULTS = {"head": "mlp", "backbone": "escnn", "kernels": "resnet", "uncertainty": False}


def migrate(payload: Dict[str, Any]) -> Dict[str, Any]:
    """``payload`` (any supported version) in the current schema; a version-1 payload is upgraded in place."""
    version = payload.get("version")
    if version not in range(1, CHECKPOINT_VERSION + 1):
        raise ValueError(f"checkpoint version {version} is not supported (this eposenet reads 1 to "
                         f"{CHECKPOINT_VERSION})")
    notes: List[str] = []
    if version == 1:
        _from_version_1(payload, notes)
    if version <= 2:
        _from_version_2(payload)
    if version <= 3 and payload.get("args") is not None:
        payload["args"].setdefault("phase_jitter", 0.0)
    if version <= 4 and payload.get("args") is not None:
        payload["args"].setdefault("calibration_frames", 0)
    if version <= 5 and payload.get("args") is not None:
        payload["args"].setdefault("light_jitter", 0.0)
    payload["migrated"] = notes
    payload["version"] = CHECKPOINT_VERSION
    return payload


def _from_version_1(payload: Dict[str, Any], notes: List[str]) -> None:
    model_config = payload["model_config"]
    for key, value in _MODEL_DEFAULTS.items():
        model_config.setdefault(key, value)
    args = payload.get("args")
    if args is not None:
        for key in ("head", "backbone", "kernels"):
            if args.get(key) is None:
                args[key] = model_config[key]
        args.setdefault("val_split", "tail")
        if "val_fraction" not in args and args.get("val_data") is None:
            _unscore(payload)
            notes.append("this run was made when validation was the test split; it now validates on held-out "
                         "training frames, so best.ckpt is chosen anew from here on")
    if any(SCORE_KEY not in row for row in payload.get("log", [])):
        _unscore(payload)
        notes.append("this run's log predates the validation score; best.ckpt is chosen anew from here on")
    scheduler = payload.get("scheduler")
    if scheduler is not None and "lr_lambdas" not in scheduler:
        payload["scheduler"] = {"base_lrs": scheduler["base_lrs"], "last_epoch": int(scheduler["last_epoch"]),
                                "_step_count": int(scheduler.get("_step_count", 1)),
                                "_last_lr": scheduler.get("_last_lr", scheduler["base_lrs"]),
                                "_get_lr_called_within_step": False, "lr_lambdas": [None]}
    payload.setdefault("uncertainty_calibration", None)


def _from_version_2(payload: Dict[str, Any]) -> None:
    if payload.get("args") is not None:
        payload["args"].setdefault("calibration", "ml")
    if isinstance(payload.get("uncertainty_calibration"), dict):
        payload["uncertainty_calibration"].setdefault("method", "ml")


def _unscore(payload: Dict[str, Any]) -> None:
    """Take the log's rows out of the race for best.ckpt."""
    for row in payload.get("log", []):
        row.pop(SCORE_KEY, None)
    payload["best"] = math.inf
