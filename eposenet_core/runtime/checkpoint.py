"""Checkpoint files: written atomically, read without executing code from the file.

A checkpoint is a dict of tensors, numbers, strings and containers saved with
torch.save and loaded with ``weights_only=True``, so a tampered file cannot
run code; a truncated or foreign file raises :class:`CheckpointError` with one
readable line.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any, Dict

import torch

from .migration import CHECKPOINT_VERSION, migrate
from .vocabulary import CheckpointError

CHECKPOINT_KIND = "eposenet-checkpoint"
LAST_NAME = "last.ckpt"
BEST_NAME = "best.ckpt"


def save_checkpoint(path: Path, payload: Dict[str, Any]) -> None:
    """Write ``payload`` to ``path`` through a temporary file in the same folder and a rename,
    so a crash mid-write leaves the previous checkpoint intact."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as stream:
            torch.save({"kind": CHECKPOINT_KIND, "version": CHECKPOINT_VERSION, **payload}, stream)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def resolve_checkpoint(path: Path) -> Path:
    """A checkpoint file, or a run folder's last checkpoint (falling back to its best one).

    The last checkpoint ends the cosine schedule; best.ckpt is chosen on validation frames beside the
    training route, and on a new route it erred more than last.ckpt in every run measured
    (docs/training.md, "The run folder").
    """
    path = Path(path)
    if path.is_dir():
        for name in (LAST_NAME, BEST_NAME):
            if (path / name).is_file():
                return path / name
        raise CheckpointError(f"{path}: run folder holds no {LAST_NAME} or {BEST_NAME}")
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    return path


def load_checkpoint(path: Path) -> Dict[str, Any]:
    """The payload of a checkpoint file or run folder, loaded with ``weights_only=True`` and migrated to the
    current schema (runtime/migration.py)."""
    path = resolve_checkpoint(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{path}: not a readable checkpoint (truncated, tampered or another format): "
                              f"{reason[:200]}") from exc
    if not isinstance(payload, dict) or payload.get("kind") != CHECKPOINT_KIND:
        raise CheckpointError(f"{path}: not an eposenet checkpoint")
    try:
        return migrate(payload)
    except ValueError as exc:
        raise CheckpointError(f"{path}: {exc}") from exc
    except (KeyError, TypeError, AttributeError) as exc:
        raise CheckpointError(f"{path}: a malformed version-{payload.get('version')} checkpoint "
                              f"({type(exc).__name__}: {exc})") from exc
