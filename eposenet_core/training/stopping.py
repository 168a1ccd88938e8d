"""When a run validates and when it stops early: ``--validate-every``, ``--time-budget``, ``--plateau-patience``.

The budget counts training time of this invocation only, so a resumed run gets
the whole budget again. Under torchrun rank 0's answers are broadcast, so
every process stops after the same epoch.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from .config import TrainConfig


@dataclass(frozen=True)
class StopRules:
    """The three run-time rules of a :class:`TrainConfig`."""

    config: TrainConfig

    def over_budget(self, spent_s: float) -> bool:
        return bool(self.config.time_budget and spent_s >= self.config.time_budget)

    def stop_reason(self, epoch: int, spent_s: float, stale_epochs: int) -> Optional[str]:
        """Why the run stops before training the next epoch, or None to go on."""
        if self.over_budget(spent_s):
            return f"time budget of {self.config.time_budget:.0f} s reached after {epoch} epochs"
        if self.config.plateau_patience and stale_epochs >= self.config.plateau_patience:
            return f"validation plateau: no improvement for {stale_epochs} epochs, stopping after {epoch}"
        return None

    def validation_due(self, epoch: int, spent_s: float) -> bool:
        """Whether the epoch just trained validates and checkpoints: every --validate-every epochs, the last
        epoch, and the epoch that uses up the time budget (so a stopping run always leaves its last epoch)."""
        return epoch % self.config.validate_every == 0 or epoch >= self.config.epochs or self.over_budget(spent_s)
