"""The options of one training run, frozen between the command line and the Trainer.

``eposenet-train`` parses its options into a :class:`TrainConfig`; the Trainer
reads nothing else. Every field is checkpointed (``args`` in the checkpoint)
except those marked ``checkpointed=False``; the fields marked ``resume=True``
say when and where a run runs, never what it optimises, and are the only ones
``--resume`` may change (docs/training.md).
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Dict, Iterable, Optional, Tuple


def _run_time(**kwargs: Any) -> Any:
    return field(metadata={"resume": True, **kwargs})


@dataclass(frozen=True)
class TrainConfig:
    """One run's options, as ``eposenet-train --help`` describes them."""

    # data and validation
    data: Optional[Path]
    val_data: Optional[Path]
    val_fraction: float
    val_split: str
    calibration_frames: Optional[int]  # None: the default count (data/datasets/base.py)
    train_fraction: float
    image_topic: Optional[str]
    pose_topic: Optional[str]
    pose_tf: Optional[Tuple[str, str]]
    max_gap: float
    camera_mounting: Optional[Tuple[float, ...]]
    scene_seed: int
    synthetic_size: Tuple[int, int]
    train_frames: int
    test_frames: int
    train_roll: float
    test_roll: float
    # model
    image_size: int
    crop_size: int
    group_order: int
    backbone: str
    kernels: str
    pretrained: Optional[Path]
    width: float
    mlp_dims: Tuple[int, int]
    head: str
    uncertainty: bool
    calibration: str
    likelihood: str
    standardize_positions: bool
    # optimisation
    batch_size: int
    lr: float
    lr_schedule: str
    warmup_epochs: int
    weight_decay: float
    ema: float
    roll_augment: float
    phase_jitter: float
    colour_jitter: float
    light_jitter: float
    s_t: float
    s_q: float
    seed: int
    sync_bn: bool
    # when and where it runs: --resume may change these
    out: Optional[Path] = _run_time()
    epochs: Optional[int] = _run_time()  # None: the default length, set once the training frames are counted
    time_budget: float = _run_time()
    plateau_patience: int = _run_time()
    validate_every: int = _run_time()
    device: str = _run_time()
    num_threads: int = _run_time()
    quiet: bool = _run_time()
    dist_timeout: float = _run_time()
    workers: Optional[int] = _run_time()  # None: the device's default (training/trainer.py)
    cache_dir: Optional[Path] = _run_time()
    resume: Optional[Path] = _run_time(checkpointed=False)

    @classmethod
    def from_options(cls, options: Dict[str, Any]) -> "TrainConfig":
        """A config from parsed options (a dict of argparse destinations; unknown keys are ignored)."""
        values = {f.name: options[f.name] for f in fields(cls)}
        for name in ("data", "val_data", "out", "cache_dir", "pretrained", "resume"):
            values[name] = Path(values[name]) if values[name] else None
        for name in ("mlp_dims", "synthetic_size", "camera_mounting", "pose_tf"):
            values[name] = tuple(values[name]) if values[name] is not None else None
        return cls(**values)

    @classmethod
    def from_namespace(cls, args: argparse.Namespace) -> "TrainConfig":
        return cls.from_options(vars(args))

    def to_checkpoint(self) -> Dict[str, Any]:
        """The checkpointed fields as plain values, paths absolute so export finds the data from anywhere."""
        out = {}
        for f in fields(self):
            if f.metadata.get("checkpointed", True):
                value = getattr(self, f.name)
                out[f.name] = str(value.resolve()) if isinstance(value, Path) else value
        return out

    def resumed(self, changes: Dict[str, Any]) -> "TrainConfig":
        """This config with run-time fields changed; any other field is refused, since it would silently not
        apply to a run that continues as it was made."""
        refused = sorted(set(changes) - RESUME_FIELDS)
        if refused:
            allowed = option_flags(f.name for f in fields(self) if f.name in RESUME_FIELDS - {"resume"})
            raise ValueError(f"--resume continues the run as it was made, so {option_flags(refused)} cannot change; "
                             f"only {allowed} may be given with it")
        return replace(self, **changes)


RESUME_FIELDS = frozenset(f.name for f in fields(TrainConfig) if f.metadata.get("resume"))


def option_flags(names: Iterable[str]) -> str:
    """Command-line spellings of option destinations, comma-separated (``data`` is the positional DATA)."""
    return ", ".join("DATA" if name == "data" else f"--{name.replace('_', '-')}" for name in names)
