"""--phase-jitter: the equivariant head's roll phase turned by a random angle in training only, in the
rotation back and in the roll of the orientation alike (docs/model.md#phase-jitter)."""
import math

import pytest
import torch

from eposenet_core.commands.train import parse_run_args, validate_args
from eposenet_core.runtime.checkpoint import load_checkpoint
from eposenet_core.models.heads import EquivariantHead
from tiny_runs import TINY_ARGS, final_parameters, max_difference, train

FIELDS, ORDER = 3, 8


def head_and_features(jitter_deg: float):
    torch.manual_seed(0)
    head = EquivariantHead(FIELDS, ORDER, (16, 16))
    head.phase_jitter = math.radians(jitter_deg)
    return head, torch.randn(5, FIELDS * ORDER)


def test_evaluation_never_jitters():
    head, features = head_and_features(22.5)
    plain = EquivariantHead(FIELDS, ORDER, (16, 16))
    plain.load_state_dict(head.state_dict())
    head.eval(), plain.eval()
    with torch.no_grad():
        for a, b in zip(head.regress(features), plain.regress(features)):
            assert torch.equal(a, b)


def test_a_jittered_frame_is_answered_as_if_its_phase_were_turned_by_the_drawn_angle(monkeypatch):
    """The jitter must enter the rotation back and the orientation's roll alike; the same head with the
    phase itself turned by the drawn angles (an exact, independent route) gives the same pose, while the
    unjittered pose differs (so the check can fail)."""
    head, features = head_and_features(22.5)
    head.train()
    torch.manual_seed(1)
    with torch.no_grad():
        jittered = head.regress(features)
    torch.manual_seed(1)
    drawn = head.phase_jitter * (2.0 * torch.rand(len(features)) - 1.0)
    assert drawn.abs().max() <= head.phase_jitter and drawn.abs().max() > 0
    head.phase_jitter = 0.0
    with torch.no_grad():
        unjittered = head.regress(features)
        phase = head.roll_phase
        monkeypatch.setattr(head, "roll_phase", lambda real, imag: phase(real, imag) + drawn)
        turned = head.regress(features)
    for name, a, b in zip(("position", "orientation"), jittered[:2], turned[:2]):
        assert torch.allclose(a, b, atol=1e-6), name
    assert not torch.allclose(jittered[0], unjittered[0], atol=1e-4)
    assert not torch.allclose(jittered[1], unjittered[1], atol=1e-4)


def test_the_default_is_half_the_groups_step_for_the_equivariant_head_only(tmp_path):
    out = ["--out", str(tmp_path)]
    assert parse_run_args(out).phase_jitter == 22.5
    assert parse_run_args([*out, "--group-order", "4"]).phase_jitter == 45.0
    assert parse_run_args([*out, "--head", "mlp"]).phase_jitter == 0.0
    assert parse_run_args([*out, "--group-order", "1"]).phase_jitter == 0.0
    assert parse_run_args([*out, "--phase-jitter", "0"]).phase_jitter == 0.0
    with pytest.raises(ValueError, match="needs --head equivariant"):
        validate_args(parse_run_args([*out, "--head", "mlp", "--phase-jitter", "10"]))
    with pytest.raises(ValueError, match=r"must be in \[0, 180\]"):
        validate_args(parse_run_args([*out, "--phase-jitter", "-1"]))


def test_the_trainer_jitters_the_head_it_trains(tmp_path):
    """Two runs of one seed differ by the jitter alone, and each checkpoint records what it trained with."""
    common = [*TINY_ARGS, "--group-order", "4", "--epochs", "1", "--seed", "0"]
    assert train([*common, "--out", str(tmp_path / "jitter")]).returncode == 0
    assert train([*common, "--out", str(tmp_path / "plain"), "--phase-jitter", "0"]).returncode == 0
    jittered, plain = final_parameters(tmp_path / "jitter"), final_parameters(tmp_path / "plain")
    assert max_difference(jittered, plain) > 1e-6
    assert load_checkpoint(tmp_path / "jitter" / "last.ckpt")["args"]["phase_jitter"] == 45.0
    assert load_checkpoint(tmp_path / "plain" / "last.ckpt")["args"]["phase_jitter"] == 0.0
