"""torchvision's ResNet18 as the classical baseline, and the e2wrn kernel option of the escnn backbone."""

import numpy as np
import pytest
import torch
from cli_harness import run_command

from eposenet_core.runtime.checkpoint import load_checkpoint
from eposenet_core.models.classical_backbone import ClassicalResNet18, import_torchvision_models
from eposenet_core.models.epose_net import EPoseNet, ModelConfig, count_parameters

SMALL = dict(width=0.25, mlp_dims=(32, 32))


def test_width_one_is_torchvisions_resnet18_without_its_classifier():
    ours = ClassicalResNet18(1.0).state_dict()
    theirs = {k: v for k, v in import_torchvision_models().resnet18().state_dict().items() if not k.startswith("fc.")}
    assert {k: tuple(v.shape) for k, v in ours.items()} == {k: tuple(v.shape) for k, v in theirs.items()}
    # full 3x3 and 7x7 kernels: 11.2M parameters less fc's 0.5M, unlike escnn's band-limited N=1 basis
    assert count_parameters(ClassicalResNet18(1.0)) == 11_176_512
    # compared at width 0.125, where escnn builds N=1 in seconds rather than minutes (the ratio, 0.672, is the
    # same at widths 0.125, 0.25 and 0.5: both count channels squared)
    escnn_n1 = EPoseNet(ModelConfig(group_order=1, width=0.125)).backbone
    assert count_parameters(escnn_n1) < 0.8 * count_parameters(ClassicalResNet18(0.125))


def test_shapes_and_dense_export_equal_the_model():
    torch.manual_seed(0)
    model = EPoseNet(ModelConfig(backbone="resnet18", group_order=1, **SMALL))
    model.train()
    with torch.no_grad():
        model(torch.rand(4, 3, 65, 65))  # non-trivial BatchNorm statistics
    model.eval()
    x = torch.rand(3, 3, 65, 65)
    with torch.no_grad():
        t, q = model(x)
        t_dense, q_dense = model.export()(x)[:2]
    assert t.shape == (3, 3) and q.shape == (3, 4)
    assert torch.allclose(q.norm(dim=1), torch.ones(3), atol=1e-5)
    assert torch.equal(t, t_dense) and torch.equal(q, q_dense)
    assert model.feature_map(x).shape == (3, 128, 3, 3)


def test_resnet18_refuses_a_group_and_an_equivariant_head():
    with pytest.raises(ValueError, match="group order is 1"):
        EPoseNet(ModelConfig(backbone="resnet18", group_order=8))
    with pytest.raises(ValueError, match="N >= 2"):
        EPoseNet(ModelConfig(backbone="resnet18", group_order=1, head="equivariant"))


def test_pretrained_weights_load_and_a_foreign_file_is_refused(tmp_path):
    torch.manual_seed(3)
    reference = import_torchvision_models().resnet18()
    good = tmp_path / "resnet18_imagenet.pth"
    torch.save(reference.state_dict(), good)
    backbone = ClassicalResNet18(1.0)
    backbone.load_pretrained(good)
    assert torch.equal(backbone.layer3[1].conv2.weight, reference.layer3[1].conv2.weight)
    assert torch.equal(backbone.bn1.running_var, reference.bn1.running_var)
    # torchvision's published files carry no BatchNorm num_batches_tracked counters: they still load
    published = tmp_path / "published.pth"
    torch.save({k: v for k, v in reference.state_dict().items() if not k.endswith("num_batches_tracked")}, published)
    ClassicalResNet18(1.0).load_pretrained(published)
    wrong = tmp_path / "other.pth"
    torch.save({"conv1.weight": torch.zeros(8, 3, 3, 3)}, wrong)
    with pytest.raises(ValueError, match="missing: .*shape differs: conv1.weight"):
        backbone.load_pretrained(wrong)


def test_a_short_training_run_starts_from_the_pretrained_file_and_exports(tmp_path):
    torch.manual_seed(4)
    weights = tmp_path / "imagenet.pth"
    reference = import_torchvision_models().resnet18().state_dict()
    torch.save(reference, weights)
    run = tmp_path / "run"
    args = ["--scene-seed", "3", "--synthetic-size", "40", "24", "--train-frames", "24", "--test-frames", "8",
            "--image-size", "36", "--crop-size", "33", "--mlp-dims", "16", "16", "--batch-size", "8", "--quiet",
            "--num-threads", "1", "--workers", "0", "--epochs", "1", "--lr", "1e-9", "--backbone", "resnet18",
            "--pretrained", str(weights), "--out", str(run)]
    result = run_command("train", args)
    assert result.returncode == 0, result.stderr
    payload = load_checkpoint(run / "last.ckpt")
    assert payload["model_config"]["backbone"] == "resnet18" and payload["model_config"]["group_order"] == 1
    # one step at lr 1e-9 leaves the ImageNet filters where they started
    stem = payload["model"]["backbone.conv1.weight"]
    assert torch.allclose(stem, reference["conv1.weight"], atol=1e-6)
    out = tmp_path / "model.onnx"
    export = run_command("export", [run, "-o", out])
    assert export.returncode == 0, export.stderr
    assert "resnet18" in export.stdout


def test_pretrained_needs_the_full_width_resnet18(tmp_path):
    weights = tmp_path / "w.pth"
    torch.save({}, weights)
    result = run_command("train", ["--out", tmp_path / "r", "--pretrained", weights])
    assert result.returncode != 0
    assert result.stderr.strip().count("\n") == 0 and "--backbone resnet18" in result.stderr
    assert not (tmp_path / "r" / "last.ckpt").exists()


@pytest.mark.parametrize("kernels,size", [("resnet", 3), ("e2wrn", 5)])
def test_e2wrn_kernels_are_5x5_for_n8_and_stay_rot90_equivariant(kernels, size):
    torch.manual_seed(5)
    model = EPoseNet(ModelConfig(group_order=8, kernels=kernels, head="equivariant", **SMALL)).eval()
    assert model.backbone[4].conv1.kernel_size == size
    x = torch.rand(1, 3, 65, 65)
    with torch.no_grad():
        t, _ = model(x)
        t_rot, _ = model(torch.rot90(x, 1, dims=(2, 3)))
    assert float((t_rot - t).abs().max()) < 1e-4 * float(t.abs().max())
    dense = model.export()
    with torch.no_grad():
        assert np.allclose(dense(x)[0].numpy(), t.numpy(), atol=1e-5)


def test_e2wrn_keeps_3x3_for_n4():
    model = EPoseNet(ModelConfig(group_order=4, kernels="e2wrn", **SMALL))
    assert model.backbone[4].conv1.kernel_size == 3
