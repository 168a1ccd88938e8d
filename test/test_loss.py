"""The learned-weights loss treats q and -q as one rotation, so w = 0 is no cliff."""
import numpy as np
import torch

from eposenet_core import geometry
from eposenet_core.training.loss import LearnedWeightsLoss


def about_x(deg: float) -> torch.Tensor:
    return torch.tensor(geometry.quaternion_from_axis_angle([1.0, 0.0, 0.0], np.radians(deg)))[None].float()


def test_rotations_a_few_degrees_apart_across_w_zero_have_a_small_loss():
    q, q_gt = about_x(178.0), about_x(182.0)  # canonical w >= 0: these sit on opposite sides of w = 0
    assert float(q[0, 1] * q_gt[0, 1]) < 0, "the two canonical quaternions must have flipped signs"
    _, _, loss_q = LearnedWeightsLoss()(torch.zeros(1, 3), q, torch.zeros(1, 3), q_gt)
    chord = 2 * np.sin(np.radians(4.0) / 4)  # |q - q_gt| of a 4-degree rotation
    assert abs(float(loss_q) - chord) < 1e-5
    # without the sign choice the same pair would be about 1.4 apart
    assert float(torch.linalg.vector_norm(q_gt - q)) > 1.4


def test_loss_still_grows_with_the_rotation_angle():
    losses = [float(LearnedWeightsLoss()(torch.zeros(1, 3), about_x(a), torch.zeros(1, 3), about_x(0.0))[2])
              for a in (5.0, 45.0, 120.0)]
    assert losses == sorted(losses) and losses[0] < 0.1 < losses[-1]
