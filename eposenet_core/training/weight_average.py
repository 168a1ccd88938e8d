"""An exponential moving average of the model's weights and BatchNorm statistics (``--ema``): the model
that is validated, checkpointed as ``model`` and exported, while the optimiser trains the raw weights.

torch's AveragedModel pairs parameters and buffers by position; escnn's convolutions keep derived
buffers (the expanded filter) whose shape changes after the first training forward, which breaks that
pairing. So the average is kept by name, over the parameters and the BatchNorm statistics only: the
derived buffers are recomputed from the averaged weights whenever the model runs or exports.
"""
from __future__ import annotations

import copy
from typing import List, Optional, Tuple

import torch

from ..models.epose_net import EPoseNet

STATISTICS = ("running_mean", "running_var", "num_batches_tracked")


def averaged_tensors(model: torch.nn.Module) -> List[Tuple[str, torch.Tensor]]:
    """(name, tensor) of what the average covers: every parameter and every BatchNorm statistic."""
    named = [(name, p) for name, p in model.named_parameters()]
    named += [(name, b) for name, b in model.named_buffers() if name.rsplit(".", 1)[-1] in STATISTICS]
    return named


class WeightAverage:
    """EMA with ``decay`` per optimiser step: after step t, ``average = decay * average + (1 - decay) * weights``;
    the first step copies the weights (as torch.optim.swa_utils.get_ema_multi_avg_fn does)."""

    def __init__(self, model: EPoseNet, decay: float):
        if not 0.0 < decay < 1.0:
            raise ValueError(f"the EMA decay must be in (0, 1), got {decay}")
        self.decay = decay
        self.module: EPoseNet = copy.deepcopy(model)
        for parameter in self.module.parameters():
            parameter.requires_grad_(False)
        self.steps = 0
        # (average, model) tensor pairs, found once per trained model: walking escnn's modules for them
        # takes longer than a training step of a small model (bench/RESULTS.md, "Training recipe")
        self._pairs: List[Tuple[torch.Tensor, torch.Tensor]] = []
        self._paired_with: Optional[int] = None

    @torch.no_grad()
    def update(self, model: EPoseNet) -> None:
        """Fold the weights after an optimiser step into the average (the unwrapped model under DDP)."""
        if self._paired_with != id(model):
            current = dict(averaged_tensors(model))
            self._pairs = [(average, current[name]) for name, average in averaged_tensors(self.module)]
            self._paired_with = id(model)
        for average, value in self._pairs:
            value = value.detach()
            if self.steps == 0 or not average.is_floating_point():
                average.copy_(value)
            else:
                average.lerp_(value, 1.0 - self.decay)
        self.steps += 1

    def restore_steps(self, steps: int) -> None:
        """Continue a resumed run's average; the tensors are paired anew at the next update."""
        self.steps = int(steps)
        self._paired_with = None
