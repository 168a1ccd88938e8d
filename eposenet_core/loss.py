"""The learned-weights pose loss of Kendall & Cipolla (CVPR 2017), as used by E-PoseNet.

L = Lt * exp(-st) + st + Lq * exp(-sq) + sq, where Lt = ||t_gt - t||_2,
Lq = min(||q_gt - q/||q|| ||_2, ||q_gt + q/||q|| ||_2) and st, sq are learned:
the network balances the two terms itself instead of needing a hand-tuned
beta per scene. q and -q are one rotation, so Lq takes the nearer sign: with
both forced to w >= 0, two rotations a degree apart across w = 0 would
otherwise be 1.4 apart in the loss.
"""
from __future__ import annotations

from typing import Tuple

import torch


class LearnedWeightsLoss(torch.nn.Module):
    """Homoscedastic-uncertainty weighting of position and orientation losses."""

    def __init__(self, s_t: float = 0.0, s_q: float = -3.0):
        super().__init__()
        self.s_t = torch.nn.Parameter(torch.tensor(float(s_t)))
        self.s_q = torch.nn.Parameter(torch.tensor(float(s_q)))

    def forward(self, position: torch.Tensor, quaternion: torch.Tensor, position_gt: torch.Tensor,
                quaternion_gt: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Return (total loss, mean position loss, mean orientation loss) of a batch."""
        loss_t = torch.linalg.vector_norm(position_gt - position, dim=1).mean()
        q = torch.nn.functional.normalize(quaternion, dim=1, eps=1e-8)
        loss_q = torch.minimum(torch.linalg.vector_norm(quaternion_gt - q, dim=1),
                               torch.linalg.vector_norm(quaternion_gt + q, dim=1)).mean()
        total = loss_t * torch.exp(-self.s_t) + self.s_t + loss_q * torch.exp(-self.s_q) + self.s_q
        return total, loss_t.detach(), loss_q.detach()
