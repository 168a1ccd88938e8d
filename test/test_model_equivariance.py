"""The backbone commutes with 90-degree image rotation for N=8, and visibly does not for N=1."""
import pytest
import torch

from eposenet_core.models.epose_net import EPoseNet, ModelConfig

SIDE = 65  # 1 mod 32: every stride-2 stage keeps an odd size, so rot90 is exact


def rotated_feature_error(group_order: int, seed: int = 0) -> float:
    """Relative error between features(rot90(x)) and rot90(features(x)) with fields shifted by N/4."""
    torch.manual_seed(seed)
    model = EPoseNet(ModelConfig(group_order=group_order, width=0.125, mlp_dims=(32, 32))).eval()
    x = torch.rand(2, 3, SIDE, SIDE)
    with torch.no_grad():
        f = model.features(x).tensor
        f_rot = model.features(torch.rot90(x, 1, dims=(2, 3))).tensor
    b, c, h, w = f.shape
    n = group_order
    expected = torch.rot90(f, 1, dims=(2, 3)).reshape(b, c // n, n, w, h)
    expected = torch.roll(expected, shifts=n // 4, dims=2).reshape(b, c, w, h)
    return float((f_rot - expected).norm() / f_rot.norm())


def test_c8_backbone_is_rot90_equivariant():
    error = rotated_feature_error(8)
    print(f"C8 relative equivariance error under rot90: {error:.2e}")
    assert error < 1e-4


def test_c8_check_fails_with_wrong_channel_shift():
    """The same comparison without the cyclic shift must fail, so the check above has teeth."""
    torch.manual_seed(0)
    model = EPoseNet(ModelConfig(group_order=8, width=0.25, mlp_dims=(32, 32))).eval()
    x = torch.rand(1, 3, SIDE, SIDE)
    with torch.no_grad():
        f = model.features(x).tensor
        f_rot = model.features(torch.rot90(x, 1, dims=(2, 3))).tensor
    unshifted = torch.rot90(f, 1, dims=(2, 3))
    assert float((f_rot - unshifted).norm() / f_rot.norm()) > 0.1


def test_n1_backbone_is_not_rot90_equivariant():
    error = rotated_feature_error(1)
    print(f"N=1 relative equivariance error under rot90: {error:.2e}")
    assert error > 0.1


@pytest.mark.parametrize("group_order", [4, 8])
def test_pose_of_rotated_image_differs_only_through_the_head(group_order):
    """Pooled features of the rotated image are a channel permutation of the original's."""
    torch.manual_seed(1)
    model = EPoseNet(ModelConfig(group_order=group_order, width=0.25, mlp_dims=(32, 32))).eval()
    x = torch.rand(1, 3, SIDE, SIDE)
    with torch.no_grad():
        pooled = model.features(x).tensor.mean(dim=(2, 3))
        pooled_rot = model.features(torch.rot90(x, 1, dims=(2, 3))).tensor.mean(dim=(2, 3))
    n = group_order
    shifted = torch.roll(pooled.reshape(1, -1, n), n // 4, dims=2).reshape(1, -1)
    assert torch.allclose(pooled_rot, shifted, rtol=1e-4, atol=1e-5)
    assert not torch.allclose(pooled_rot, pooled, rtol=1e-2, atol=1e-3)
