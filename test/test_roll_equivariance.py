"""Roll equivariance of the pose: the renderer pins the sign, the equivariant head follows it exactly
(escnn model, dense export, TorchScript, a trained model), the paper's MLP head does not."""

import numpy as np
import pytest
import torch
from cli_harness import run_command
from random_models import SIDE, random_model

from eposenet_core import geometry
from eposenet_core.models.epose_net import EPoseNet, ModelConfig
from eposenet_core.runtime.model_files import load_torch_model
from eposenet_core.data.roll_augmentation import rolled_quaternion
from eposenet_core.data.synthetic_scene import Intrinsics, SyntheticScene, camera_rotation

ROLL_90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # Rz(+90 deg)


def test_renderer_pins_the_direction_of_a_positive_roll():
    """A camera rolled by +90 deg (R @ Rz(+90)) sees torch.rot90(image, 1, dims=(2, 3)), not k=-1."""
    scene = SyntheticScene(0)
    intrinsics = Intrinsics.from_fov(SIDE, SIDE, 70.0)  # square, principal point at the centre
    position, rotation = np.array([1.0, 0.5, 1.5]), camera_rotation(0.3, 0.1, 0.2)
    upright = torch.from_numpy(scene.render(intrinsics, position, rotation)).permute(2, 0, 1)[None].float()
    rolled = torch.from_numpy(scene.render(intrinsics, position, rotation @ ROLL_90)).permute(2, 0, 1)[None].float()
    assert torch.equal(torch.rot90(upright, 1, dims=(2, 3)), rolled)
    assert (torch.rot90(upright, -1, dims=(2, 3)) - rolled).abs().mean() > 10


def rolled_pose_errors(regressor, x: torch.Tensor, quarter_turns: int):
    """Relative position change and orientation error against R @ Rz(90 deg * k) for rot90(x, k)."""
    with torch.no_grad():
        t, q = regressor(x)[:2]
        t_rot, q_rot = regressor(torch.rot90(x, quarter_turns, dims=(2, 3)))[:2]
    position = float((t_rot - t).norm() / t.norm())
    expected = np.stack([rolled_quaternion(v, 90.0 * quarter_turns) for v in q.double().numpy()])
    orientation = float(geometry.orientation_error_deg(q_rot.double().numpy(), expected).max())
    return position, orientation


@pytest.mark.parametrize("group_order", [4, 8])
@pytest.mark.parametrize("quarter_turns", [1, 2, -1])
def test_equivariant_head_rolls_the_pose_with_the_image(group_order, quarter_turns):
    model = random_model(group_order, "equivariant")
    x = torch.rand(3, 3, SIDE, SIDE)
    position, orientation = rolled_pose_errors(model, x, quarter_turns)
    print(f"N={group_order} k={quarter_turns}: position {position:.1e} (relative), orientation {orientation:.1e} deg")
    assert position < 1e-4
    assert orientation < 0.01


@pytest.mark.parametrize("group_order", [4, 8])
def test_exported_and_scripted_equivariant_model_keeps_it(group_order):
    model = random_model(group_order, "equivariant")
    dense = model.export()
    scripted = torch.jit.script(dense)
    x = torch.rand(2, 3, SIDE, SIDE)
    with torch.no_grad():
        t_ref, q_ref = model(x)
        t_dense, q_dense = scripted(x)[:2]
    assert (t_ref - t_dense).abs().max() < 1e-4 and (q_ref - q_dense).abs().max() < 1e-4
    for regressor in (dense, scripted):
        position, orientation = rolled_pose_errors(regressor, x, 1)
        assert position < 1e-4
        assert orientation < 0.01


@pytest.mark.parametrize("group_order", [4, 8])
def test_mlp_head_fails_the_same_check(group_order):
    """The paper's head on the same equivariant backbone: the check above has teeth. Noise images pool to
    nearly roll-invariant features, so the position moves only about 1% (0.6-1.7% over input seeds): the
    input is seeded and the bound sits 10x above the equivariant head's."""
    x = torch.rand(3, 3, SIDE, SIDE, generator=torch.Generator().manual_seed(0))
    position, orientation = rolled_pose_errors(random_model(group_order, "mlp"), x, 1)
    assert position > 1e-3
    assert orientation > 1.0


def test_equivariant_head_needs_a_rotation_group():
    with pytest.raises(ValueError, match="N >= 2"):
        EPoseNet(ModelConfig(group_order=1, width=0.25, mlp_dims=(8, 8), head="equivariant"))


def test_trained_equivariant_model_rolls_its_pose_with_rendered_images(tmp_path):
    """A few epochs on the synthetic scene; the checkpoint, loaded as the node and eval load it, stays exact."""
    run = tmp_path / "run"
    result = run_command("train", [
        "--out", run, "--head", "equivariant", "--group-order", "4", "--scene-seed", "3", "--synthetic-size", "44",
        "33", "--train-frames", "48", "--test-frames", "8", "--image-size", "33", "--crop-size", "33", "--width",
        "0.125", "--mlp-dims", "16", "16", "--batch-size", "8", "--lr", "1e-3", "--epochs", "3", "--quiet",
        "--num-threads", "1"])
    assert result.returncode == 0, result.stderr
    model = load_torch_model(run / "last.ckpt")
    assert model.metadata["head"] == "equivariant"
    scene = SyntheticScene(3)
    intrinsics = Intrinsics.from_fov(33, 33, 70.0)
    images = [scene.render(intrinsics, np.array([0.5 * k, 1.0, 1.4]), camera_rotation(0.7 * k, 0.1, 0.0))
              for k in range(3)]
    x = torch.stack([torch.from_numpy(i).permute(2, 0, 1).float() / 255 for i in images])
    position, orientation = rolled_pose_errors(model.module, x, 1)
    assert position < 1e-4
    assert orientation < 0.01


def test_default_crop_is_exact_and_other_sizes_warn(caplog):
    from eposenet_core.runtime.preprocessing import Preprocessing, is_exact_size, nearest_exact_sizes
    from eposenet_core.commands.train import build_parser, warn_if_not_exact

    args = build_parser().parse_args([])
    assert args.crop_size == Preprocessing().crop_size == 225 and is_exact_size(225)
    assert nearest_exact_sizes(224) == (193, 225)
    with caplog.at_level("WARNING", logger="eposenet.train"):
        warn_if_not_exact(args)
        assert not caplog.records
        warn_if_not_exact(build_parser().parse_args(["--crop-size", "224"]))
        warn_if_not_exact(build_parser().parse_args(["--crop-size", "224", "--group-order", "1"]))
    assert len(caplog.records) == 1
    assert "193 and 225" in caplog.records[0].getMessage()


def test_default_head_is_equivariant_wherever_there_is_a_group():
    from eposenet_core.commands.train import parse_run_args

    assert parse_run_args(["--out", "unused"]).head == "equivariant"
    assert parse_run_args(["--out", "unused", "--group-order", "1"]).head == "mlp"
    assert parse_run_args(["--out", "unused", "--head", "mlp"]).head == "mlp"
