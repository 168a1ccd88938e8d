"""The learning-rate schedule as a closed form of the epoch, so a resumed run whose --epochs grew
continues on the longer schedule from the epoch it reached instead of restarting it."""
from __future__ import annotations

import math

SCHEDULES = ("constant", "cosine")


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
