"""Shared fixtures: tiny synthetic data written in each supported format."""
import pytest

from eposenet_core.synthetic_scene import SyntheticSpec

TINY = SyntheticSpec(seed=3, width=32, height=24, train_frames=12, test_frames=6)


@pytest.fixture(scope="session")
def tiny_spec() -> SyntheticSpec:
    return TINY


@pytest.fixture(scope="session")
def synth_bags(tmp_path_factory, tiny_spec):
    """OUT/train and OUT/test rosbag2 bags of the tiny synthetic scene, written by the CLI."""
    from eposenet_core.synth import cli

    out = tmp_path_factory.mktemp("synth") / "bags"
    assert cli([str(out), "--format", "mcap", "--quiet", "--scene-seed", "3", "--synthetic-size", "32", "24",
                "--train-frames", "12", "--test-frames", "6"]) == 0
    return out


@pytest.fixture(scope="session")
def synth_7scenes(tmp_path_factory):
    from eposenet_core.synth import cli

    out = tmp_path_factory.mktemp("synth") / "scene"
    assert cli([str(out), "--format", "7scenes", "--quiet", "--scene-seed", "3", "--synthetic-size", "32", "24",
                "--train-frames", "12", "--test-frames", "6"]) == 0
    return out
