"""The learned-weights loss treats q and -q as one rotation, so w = 0 is no cliff; its initial weights are the
trainer's."""
import numpy as np
import pytest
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


@pytest.mark.parametrize("uncertainty", [False, True])
def test_the_initial_weights_are_the_ones_asked_for(tmp_path, uncertainty):
    """--s-t / --s-q start the shared weights and, with --uncertainty, the per-frame log-scales the network
    predicts (whose bias the head alone would leave at 0); the default orientation weight is -1."""
    from eposenet_core.commands.train import load_splits, parse_run_args, validate_args
    from eposenet_core.training.distributed import DistContext
    from eposenet_core.training.loss import INITIAL_S_Q
    from eposenet_core.training.trainer import Trainer

    tiny = ["--synthetic-size", "40", "24", "--train-frames", "24", "--image-size", "24", "--crop-size", "17",
            "--width", "0.125", "--mlp-dims", "8", "8", "--out", str(tmp_path)]
    assert parse_run_args(tiny).s_q == INITIAL_S_Q == -1.0
    args = parse_run_args([*tiny, "--s-t", "0.5", "--s-q", "-2", *(["--uncertainty"] if uncertainty else [])])
    validate_args(args)
    trainer = Trainer(args, tmp_path, load_splits(args), DistContext.from_environment())
    if uncertainty:
        assert trainer.model.head.log_scale.bias.tolist() == [0.5, -2.0]
    else:
        assert (float(trainer.criterion.s_t.detach()), float(trainer.criterion.s_q.detach())) == (0.5, -2.0)


@pytest.mark.parametrize("likelihood, scale", [("laplace", 2.0), ("gaussian", np.sqrt(5.0))])
def test_the_likelihood_sets_what_the_learned_scale_converges_to(likelihood, scale):
    """Over frames erring 1 and 3, the loss is stationary where exp(s) is their mean error (laplace) or their
    root-mean-square error (gaussian), and not at the other's."""
    identity = torch.tensor([[1.0, 0.0, 0.0, 0.0]] * 2)
    errors = torch.tensor([[1.0, 0.0, 0.0], [3.0, 0.0, 0.0]])

    def gradient(s: float) -> float:
        loss = LearnedWeightsLoss(s_t=float(np.log(s)), likelihood=likelihood)
        loss(errors, identity, torch.zeros(2, 3), identity)[0].backward()
        return float(loss.s_t.grad)

    other = np.sqrt(5.0) if likelihood == "laplace" else 2.0
    assert abs(gradient(scale)) < 1e-6 < abs(gradient(other))
    with pytest.raises(ValueError, match="likelihood"):
        LearnedWeightsLoss(likelihood="cauchy")
