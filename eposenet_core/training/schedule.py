"""The learning-rate schedule as a closed form of the epoch, so a resumed run whose --epochs grew
continues on the longer schedule from the epoch it reached instead of restarting it."""
from __future__ import annotations

import logging
import math
from dataclasses import replace
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .config import TrainConfig

LOG = logging.getLogger("eposenet.train")

SCHEDULES = ("constant", "cosine")
# The default length of a run, in optimiser steps: a few hundred frames are a few steps an epoch, and 30
# epochs of them left every model far from converged (bench/RESULTS.md, "The trainer's defaults").
DEFAULT_STEPS = 1500
MIN_DEFAULT_EPOCHS = 30


def default_epochs(frames: int, batch_size: int) -> int:
    """Epochs for at least DEFAULT_STEPS optimiser steps over ``frames`` in global batches of ``batch_size``,
    and at least MIN_DEFAULT_EPOCHS: large datasets keep 30 epochs, small ones get the steps they need."""
    steps_per_epoch = max(1, math.ceil(frames / batch_size))
    return max(MIN_DEFAULT_EPOCHS, math.ceil(DEFAULT_STEPS / steps_per_epoch))


def with_length(config: "TrainConfig", frames: int) -> "TrainConfig":
    """``config`` with --epochs set: as given, or the default length for ``frames`` training frames (logged)."""
    if config.epochs is not None:
        return config
    epochs = default_epochs(frames, config.batch_size)
    LOG.info("training %d epochs: %d optimiser steps over %d frames in batches of %d (--epochs sets it)", epochs,
             epochs * math.ceil(frames / config.batch_size), frames, config.batch_size)
    return replace(config, epochs=epochs)


def learning_rate_factor(epoch: int, epochs: int, schedule: str = "cosine", warmup: int = 0) -> float:
    """Multiplier of the base rate in ``epoch`` (0-based): a linear warm-up over ``warmup`` epochs, then 1
    ('constant') or a cosine from 1 after the warm-up to 0 at ``epochs``."""
    if schedule not in SCHEDULES:
        raise ValueError(f"unknown schedule '{schedule}' (choose from {', '.join(SCHEDULES)})")
    warmup = max(0, min(int(warmup), epochs - 1))
    if epoch < warmup:
        return (epoch + 1) / (warmup + 1)
    if schedule == "cosine":
        return 0.5 * (1.0 + math.cos(math.pi * (min(epoch, epochs) - warmup) / (epochs - warmup)))
    return 1.0
