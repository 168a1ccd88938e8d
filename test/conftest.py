"""Shared fixtures: tiny synthetic data written in each supported format."""
import os

import pytest

# Under pytest-xdist (`make test` runs one worker per core) each worker's torch and OpenMP get their share
# of the cores, set before torch is imported, so the workers do not oversubscribe the machine.
if "PYTEST_XDIST_WORKER_COUNT" in os.environ:
    os.environ.setdefault("OMP_NUM_THREADS", str(max(1, (os.cpu_count() or 1)
                                                     // int(os.environ["PYTEST_XDIST_WORKER_COUNT"]))))

from eposenet_core.data.synthetic_scene import SyntheticSpec

TINY = SyntheticSpec(seed=3, width=32, height=24, train_frames=12, test_frames=6)


@pytest.fixture(scope="session")
def tiny_spec() -> SyntheticSpec:
    return TINY


@pytest.fixture(scope="session")
def synth_bags(tmp_path_factory, tiny_spec):
    """OUT/train and OUT/test rosbag2 bags of the tiny synthetic scene, written by the CLI."""
    from eposenet_core.commands.synth import cli

    out = tmp_path_factory.mktemp("synth") / "bags"
    assert cli([str(out), "--format", "mcap", "--quiet", "--scene-seed", "3", "--synthetic-size", "32", "24",
                "--train-frames", "12", "--test-frames", "6"]) == 0
    return out


@pytest.fixture(scope="session")
def synth_7scenes(tmp_path_factory):
    from eposenet_core.commands.synth import cli

    out = tmp_path_factory.mktemp("synth") / "scene"
    assert cli([str(out), "--format", "7scenes", "--quiet", "--scene-seed", "3", "--synthetic-size", "32", "24",
                "--train-frames", "12", "--test-frames", "6"]) == 0
    return out


# what a validation split would have fitted: exp(log_scale) times these is the per-axis sigma
TINY_CALIBRATION = {"position": 0.7, "orientation": 1.3}


def tiny_payload(nan_position: bool = False, uncertainty: bool = False):
    """The checkpoint payload of an untrained tiny E-PoseNet (deterministic, image-dependent output);
    ``uncertainty`` adds per-frame log-scales that vary visibly from frame to frame."""
    import torch

    from eposenet_core.models.epose_net import EPoseNet, ModelConfig
    from eposenet_core.runtime.model_files import model_state

    torch.manual_seed(0)
    config = ModelConfig(group_order=8, width=0.125, mlp_dims=(16, 16), uncertainty=uncertainty)
    model = EPoseNet(config)
    with torch.no_grad():
        if nan_position:
            model.head.position.bias.fill_(float("nan"))
        if uncertainty:
            model.head.log_scale.weight.normal_(0.0, 2.0)
    payload = {"model_config": config.to_dict(), "model": model_state(model),
               "preprocessing": {"image_size": 36, "crop_size": 33}, "data_summary": {"note": "untrained"}}
    if uncertainty:
        payload["uncertainty_calibration"] = dict(TINY_CALIBRATION)
    return payload


@pytest.fixture(scope="session")
def tiny_model(tmp_path_factory):
    """The tiny model exported to ONNX, the default deployment format."""
    from eposenet_core.runtime.model_files import save_onnx

    path = tmp_path_factory.mktemp("model") / "tiny.onnx"
    save_onnx(tiny_payload(), path)
    return path


@pytest.fixture(scope="session")
def uncertain_model(tmp_path_factory):
    """The tiny model with calibrated per-frame uncertainty, as ONNX."""
    from eposenet_core.runtime.model_files import save_onnx

    path = tmp_path_factory.mktemp("model") / "uncertain.onnx"
    save_onnx(tiny_payload(uncertainty=True), path)
    return path


@pytest.fixture(scope="session")
def fitted_model(tmp_path_factory):
    """The uncertain tiny model whose calibration carries a covariance fit: variance-matched sigma 2x the
    quantile one in position and half of it in orientation."""
    from eposenet_core.runtime.model_files import save_onnx
    from eposenet_core.runtime.uncertainty import CovarianceFit

    payload = tiny_payload(uncertainty=True)
    thresholds = {"position": (2.5, 2.8, 3.4), "orientation": (2.4, 2.7, 3.3), "pose": (3.3, 3.6, 4.2),
                  "planar": (2.6, 2.9, 3.5)}
    payload["uncertainty_calibration"]["covariance"] = CovarianceFit((2.0, 0.5), thresholds, 40).to_dict()
    path = tmp_path_factory.mktemp("model") / "fitted.onnx"
    save_onnx(payload, path)
    return path


@pytest.fixture(scope="session")
def tiny_torchscript(tmp_path_factory):
    from eposenet_core.runtime.model_files import save_torchscript

    path = tmp_path_factory.mktemp("model") / "tiny.pt"
    save_torchscript(tiny_payload(), path)
    return path


@pytest.fixture(scope="session")
def nan_model(tmp_path_factory):
    from eposenet_core.runtime.model_files import save_onnx

    path = tmp_path_factory.mktemp("model") / "nan.onnx"
    save_onnx(tiny_payload(nan_position=True), path)
    return path
