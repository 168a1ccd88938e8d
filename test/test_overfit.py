"""A tiny E-PoseNet memorises a handful of posed images: the model, loss and optimiser fit together."""
import numpy as np
import torch

from eposenet_core import geometry
from eposenet_core.training.loss import LearnedWeightsLoss
from eposenet_core.models.epose_net import EPoseNet, ModelConfig


def test_tiny_overfit_drives_errors_down():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    n_images = 4
    images = torch.rand(n_images, 3, 33, 33)
    positions = torch.tensor(rng.uniform(-1.0, 1.0, size=(n_images, 3)), dtype=torch.float32)
    axes = rng.normal(size=(n_images, 3))
    quats = np.stack([geometry.quaternion_from_axis_angle(a, rng.uniform(0.2, 1.0)) for a in axes])
    quats = torch.tensor(quats, dtype=torch.float32)

    model = EPoseNet(ModelConfig(group_order=8, width=0.125, mlp_dims=(64, 64)))
    criterion = LearnedWeightsLoss()
    optimizer = torch.optim.Adam([*model.parameters(), *criterion.parameters()], lr=2e-3,
                                 betas=(0.9, 0.999), eps=1e-5)
    model.train()
    losses = []
    for _ in range(150):  # 0.017 m and 0.9 deg after 150 steps, well inside the bounds below
        t, q = model(images)
        loss, _, _ = criterion(t, q, positions, quats)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())

    model.eval()
    with torch.no_grad():
        t, q = model(images)
    pos_err = geometry.position_error(t.numpy(), positions.numpy())
    ori_err = geometry.orientation_error_deg(q.numpy(), quats.numpy())
    print(f"loss {losses[0]:.3f} -> {losses[-1]:.3f}; median errors {np.median(pos_err):.3f} m, "
          f"{np.median(ori_err):.2f} deg")
    assert losses[-1] < losses[0] - 1.0
    assert np.median(pos_err) < 0.1
    assert np.median(ori_err) < 5.0
