"""Parameter counts, output contract and the dense/TorchScript export of E-PoseNet."""
import subprocess
import sys

import numpy as np
import pytest
import torch

from eposenet_core.models.epose_net import EPoseNet, ModelConfig, count_parameters, parameter_report

SMALL = dict(width=0.25, mlp_dims=(64, 64))


def test_c8_backbone_has_at_most_a_sixth_of_the_baseline_parameters():
    c8 = parameter_report(ModelConfig(group_order=8, width=0.125, mlp_dims=(16, 16)))
    n1 = parameter_report(ModelConfig(group_order=1, width=0.125, mlp_dims=(16, 16)))
    print(f"backbone trainable: C8 {c8.backbone_trainable:,} vs N=1 {n1.backbone_trainable:,}; "
          f"exported: C8 {c8.backbone_exported:,} vs N=1 {n1.backbone_exported:,}")
    assert c8.backbone_trainable * 6 <= n1.backbone_trainable
    # Channel matching: both export to the same dense ResNet18 shape.
    assert c8.backbone_exported == n1.backbone_exported


def test_outputs_are_positions_and_canonical_unit_quaternions():
    torch.manual_seed(0)
    model = EPoseNet(ModelConfig(group_order=4, **SMALL)).eval()
    with torch.no_grad():
        t, q = model(torch.rand(3, 3, 48, 64))
    assert t.shape == (3, 3) and q.shape == (3, 4)
    assert torch.allclose(q.norm(dim=1), torch.ones(3), atol=1e-6)
    assert bool((q[:, 0] >= 0).all())


def test_position_statistics_give_world_units():
    torch.manual_seed(0)
    model = EPoseNet(ModelConfig(group_order=4, **SMALL)).eval()
    x = torch.rand(2, 3, 33, 33)
    with torch.no_grad():
        t0, _ = model(x)
        model.set_position_statistics([10.0, -5.0, 2.0], [2.0, 2.0, 2.0])
        t1, _ = model(x)
    assert torch.allclose(t1, t0 * 2.0 + torch.tensor([10.0, -5.0, 2.0]), atol=1e-5)


def test_export_matches_escnn_model_and_survives_torchscript(tmp_path):
    torch.manual_seed(0)
    model = EPoseNet(ModelConfig(group_order=8, **SMALL))
    # Non-trivial BatchNorm statistics, so the export of running stats is exercised.
    model.train()
    with torch.no_grad():
        for _ in range(3):
            model(torch.rand(4, 3, 65, 65))
    model.eval()
    dense = model.export()
    assert model.training is False
    assert count_parameters(dense) > count_parameters(model.backbone)

    x = torch.rand(2, 3, 65, 81)
    with torch.no_grad():
        t_ref, q_ref = model(x)
        t_dense, q_dense = dense(x)[:2]
    assert (t_ref - t_dense).abs().max() < 1e-4
    assert (q_ref - q_dense).abs().max() < 1e-4

    scripted = torch.jit.script(dense)
    path = tmp_path / "model.pt"
    scripted.save(str(path))
    reloaded = torch.jit.load(str(path))
    with torch.no_grad():
        t_jit, q_jit = reloaded(x)[:2]
    assert (t_jit - t_dense).abs().max() < 1e-6
    assert (q_jit - q_dense).abs().max() < 1e-6


def test_export_leaves_training_mode_alone():
    model = EPoseNet(ModelConfig(group_order=4, **SMALL)).train()
    model.export()
    assert model.training


def test_exported_model_runs_without_escnn(tmp_path):
    """A fresh interpreter that cannot import escnn still loads and runs the TorchScript file."""
    torch.manual_seed(0)
    dense = EPoseNet(ModelConfig(group_order=8, **SMALL)).export()
    path = tmp_path / "model.pt"
    torch.jit.script(dense).save(str(path))
    code = (
        "import sys; sys.modules['escnn'] = None\n"
        "import torch\n"
        f"m = torch.jit.load({str(path)!r})\n"
        "t, q = m(torch.rand(1, 3, 65, 65))[:2]\n"
        "print(tuple(t.shape), tuple(q.shape))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "(1, 3) (1, 4)"


@pytest.mark.parametrize("group_order,head,kernels", [
    (1, "mlp", "resnet"), (8, "mlp", "resnet"), (8, "equivariant", "resnet"), (8, "equivariant", "e2wrn"),
    (4, "equivariant", "resnet")])
def test_onnx_export_equals_the_escnn_model(tmp_path, group_order, head, kernels):
    """eposenet-export's ONNX file, run by onnxruntime, against the escnn model in eval mode."""
    from eposenet_core.runtime.model_files import model_state, save_onnx
    from eposenet_core.runtime.loader import load_pose_model

    torch.manual_seed(group_order)
    config = ModelConfig(group_order=group_order, head=head, width=0.125, mlp_dims=(64, 64),  # N=1 builds in seconds
                         kernels=kernels)
    model = EPoseNet(config)
    model.set_position_statistics([1.0, 2.0, 3.0], [0.5, 2.0, 1.0])
    model.train()
    with torch.no_grad():
        model(torch.rand(4, 3, 65, 65))  # non-trivial BatchNorm statistics
    payload = {"model_config": config.to_dict(), "model": model_state(model),
               "preprocessing": {"image_size": 72, "crop_size": 65}}
    path = tmp_path / "model.onnx"
    save_onnx(payload, path)
    onnx_model = load_pose_model(path)
    assert onnx_model.metadata["head"] == head and onnx_model.metadata["group_order"] == group_order
    x = np.random.default_rng(0).random((3, 3, 65, 65), dtype=np.float32)
    with torch.no_grad():
        t_ref, q_ref = model.eval()(torch.from_numpy(x))
    t, q, _ = onnx_model.predict(x)
    assert np.abs(t - t_ref.numpy()).max() < 1e-4
    assert np.abs(q - q_ref.numpy()).max() < 1e-4
    if head == "equivariant":  # the deployed file keeps the roll equivariance
        t_rot = onnx_model.predict(np.ascontiguousarray(np.rot90(x, 1, axes=(2, 3)))).position
        assert np.abs(t_rot - t).max() < 1e-4 * np.abs(t).max()


def test_the_export_check_weighs_the_descriptor_against_its_magnitude():
    """float32 rounding of a descriptor with entries in the tens (3e-4 on 80, as a trained N=8 model with 5x5
    kernels gave) passes the export check; a descriptor a thousandth off, or 3e-4 off at entries below 1,
    does not."""
    from eposenet_core.commands.export import TOLERANCE, descriptor_difference

    expected = np.random.default_rng(0).normal(size=(2, 256)).astype(np.float32)
    large = expected * (80.0 / np.abs(expected).max())
    assert descriptor_difference(large, large + 3e-4) < TOLERANCE
    assert descriptor_difference(large, large * 1.001) > TOLERANCE
    small = expected * (0.5 / np.abs(expected).max())
    assert descriptor_difference(small, small + 3e-4) > TOLERANCE
    assert descriptor_difference(small, small + 1e-6) < TOLERANCE


def test_model_info_counts_each_order_with_the_trainers_default_kernels(capsys):
    """eposenet-model-info reports N=8 with the 5x5 kernels it trains with by default and N=4 with 3x3; a given
    --kernels is used for every N."""
    from eposenet_core.commands.model_info import main

    def rows(*options: str):
        assert main(["--width", "0.125", *options]) == 0
        return [line.split() for line in capsys.readouterr().out.splitlines()[1:]]

    default = rows("--group-order", "8", "4")
    assert [(r[0], r[2]) for r in default] == [("8", "e2wrn"), ("4", "resnet")]
    expected = parameter_report(ModelConfig(group_order=8, width=0.125, kernels="e2wrn")).backbone_trainable
    assert default[0][3] == f"{expected:,}"
    resnet = rows("--group-order", "8", "--kernels", "resnet")
    assert resnet[0][2] == "resnet" and resnet[0][3] != default[0][3]


def test_model_info_prints_each_answers_covariance_fit_and_says_when_there_is_none(capsys, fitted_model,
                                                                                   uncertain_model, tiny_model):
    from eposenet_core.commands.model_info import main

    assert main(["--model", str(fitted_model)]) == 0
    fitted = capsys.readouterr().out.splitlines()
    assert fitted[-1].split()[:3] == ["regression", "2.000,", "0.500"]
    assert "2.50/2.80/3.40, 2.40/2.70/3.30, 3.30/3.60/4.20, 2.60/2.90/3.50 (40)" in fitted[-1]
    assert main(["--model", str(uncertain_model)]) == 0
    assert "no covariance fit (a file from before the fits)" in capsys.readouterr().out
    assert main(["--model", str(tiny_model)]) == 0
    assert "no per-frame uncertainty" in capsys.readouterr().out
    assert main(["--model", "/nonexistent/model.onnx"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_model_info_prints_the_refined_sigmas_factors_per_bin(capsys, tmp_path):
    from conftest import tiny_payload

    from eposenet_core.commands.model_info import main
    from eposenet_core.runtime.disagreement import SigmaWidening
    from eposenet_core.runtime.model_files import save_onnx
    from eposenet_core.runtime.retrieval import RetrievalDatabase
    from eposenet_core.runtime.uncertainty import SigmaBins

    database = RetrievalDatabase.build(np.eye(3), np.zeros(3), np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (3, 1)))
    bins = (SigmaBins((0.1, 0.3), (1.4, 0.9, 0.6)), SigmaBins((0.02, 0.05), (0.3, 0.2, 0.25)))
    database.widening = SigmaWidening(0.5, 1.0, 1.0, 1.0, 60, bins=bins)
    save_onnx(tiny_payload(uncertainty=True), tmp_path / "binned.onnx", database)
    assert main(["--model", str(tmp_path / "binned.onnx")]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == (
        "the refined sigma is calibrated per 3 bins of its uncalibrated value (--sigma-bins), factors lowest bin "
        "first: position 1.4, 0.9, 0.6; orientation 0.3, 0.2, 0.25")
