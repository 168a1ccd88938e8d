"""eposenet-features: the feature-map comparison and the orientation field of N=8 vs N=1."""
import re

import cv2
import numpy as np
import torch

from eposenet_core.runtime.checkpoint import save_checkpoint
from eposenet_core.commands.features import main
from eposenet_core.models.epose_net import EPoseNet, ModelConfig
from eposenet_core.runtime.model_files import model_state


def checkpoint(path, group_order):
    torch.manual_seed(0)
    config = ModelConfig(group_order=group_order, width=0.125, mlp_dims=(8, 8))
    save_checkpoint(path, {"model_config": config.to_dict(), "model": model_state(EPoseNet(config)),
                           "preprocessing": {"image_size": 72, "crop_size": 65}})
    return path


def test_features_show_equivariance_for_n8_and_not_for_n1(tmp_path, capsys):
    image = tmp_path / "view.png"
    cv2.imwrite(str(image), np.random.default_rng(0).integers(0, 256, (80, 100, 3), dtype=np.uint8))
    c8, n1 = checkpoint(tmp_path / "c8.ckpt", 8), checkpoint(tmp_path / "n1.ckpt", 1)
    assert main([str(c8), str(image), "--out", str(tmp_path / "out"), "--baseline", str(n1), "--size", "65"]) == 0
    errors = [float(e) for e in re.findall(r"check ([0-9.e+-]+)", capsys.readouterr().out)]
    assert len(errors) == 2 and errors[0] < 1e-4 and errors[1] > 0.1
    for name in ("feature_maps.png", "orientation_field.png"):
        assert (tmp_path / "out" / name).stat().st_size > 10_000
