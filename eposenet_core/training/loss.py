"""The learned-weights pose loss of Kendall & Cipolla (CVPR 2017), as used by E-PoseNet.

L = Lt * exp(-st) + st + Lq * exp(-sq) + sq, where Lt = ||t_gt - t||_2,
Lq = min(||q_gt - q/||q|| ||_2, ||q_gt + q/||q|| ||_2) and st, sq are learned:
the network balances the two terms itself instead of needing a hand-tuned
beta per scene. With per-frame (s_t, s_q) predicted by the network, the same
form is a Laplace-style likelihood whose scales track each frame's error
(``laplace``, the default); ``gaussian`` is the lighter-tailed
``0.5 * (L * exp(-s))^2 + s``, whose scale is the frame's root-mean-square
error: bench/uncertainty.py compares the two.
q and -q are one rotation, so Lq takes the nearer sign: with
both forced to w >= 0, two rotations a degree apart across w = 0 would
otherwise be 1.4 apart in the loss.
"""
from __future__ import annotations

from typing import Optional, Tuple

import torch

# Initial (s_t, s_q). The paper's (and Kendall and Cipolla's) -3 for s_q weighs orientation e^3 = 20 times
# position; at that ratio a run of the default length mostly fits orientation, and s_q, moving about lr per
# step, needs thousands of epochs to reach the balance the data asks for (about e^1 on the synthetic scene with
# standardised positions). bench/retrieval.py measured -1 against -3 (docs/training.md, "Loss weights").
INITIAL_S_T, INITIAL_S_Q = 0.0, -1.0
LIKELIHOODS = ("laplace", "gaussian")


class LearnedWeightsLoss(torch.nn.Module):
    """Homoscedastic-uncertainty weighting of position and orientation losses."""

    def __init__(self, s_t: float = INITIAL_S_T, s_q: float = INITIAL_S_Q, per_frame: bool = False,
                 likelihood: str = LIKELIHOODS[0]):
        """``per_frame``: the network predicts (s_t, s_q) per image; s_t and s_q then only record the
        last batch's means (buffers, not parameters, so nothing here is left without a gradient).
        ``likelihood``: one of LIKELIHOODS, the form each error term takes (see the module)."""
        super().__init__()
        if likelihood not in LIKELIHOODS:
            raise ValueError(f"unknown likelihood {likelihood!r} (one of {', '.join(LIKELIHOODS)})")
        self.per_frame = per_frame
        self.gaussian = likelihood == "gaussian"
        if per_frame:
            self.register_buffer("s_t", torch.tensor(float(s_t)))
            self.register_buffer("s_q", torch.tensor(float(s_q)))
        else:
            self.s_t = torch.nn.Parameter(torch.tensor(float(s_t)))
            self.s_q = torch.nn.Parameter(torch.tensor(float(s_q)))

    def forward(self, position: torch.Tensor, quaternion: torch.Tensor, position_gt: torch.Tensor,
                quaternion_gt: torch.Tensor, log_scale: Optional[torch.Tensor] = None
                ) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Return (total loss, mean position loss, mean orientation loss) of a batch.

        ``log_scale`` [B, 2], required with ``per_frame``: each image's own (s_t, s_q) from the network.
        """
        if self.per_frame != (log_scale is not None):
            raise ValueError("per-frame log-scales are needed exactly when the loss is per frame")
        loss_t = torch.linalg.vector_norm(position_gt - position, dim=1)
        q = torch.nn.functional.normalize(quaternion, dim=1, eps=1e-8)
        loss_q = torch.minimum(torch.linalg.vector_norm(quaternion_gt - q, dim=1),
                               torch.linalg.vector_norm(quaternion_gt + q, dim=1))
        s_t, s_q = (self.s_t, self.s_q) if log_scale is None else (log_scale[:, 0], log_scale[:, 1])
        if log_scale is not None:
            with torch.no_grad():
                self.s_t.copy_(s_t.mean())
                self.s_q.copy_(s_q.mean())
        total = (self._term(loss_t, s_t) + self._term(loss_q, s_q)).mean()
        return total, loss_t.mean().detach(), loss_q.mean().detach()

    def _term(self, loss: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        scaled = loss * torch.exp(-s)
        return (0.5 * scaled * scaled if self.gaussian else scaled) + s
