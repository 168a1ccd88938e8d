"""TrainConfig: the trainer's frozen options, what is checkpointed and what --resume may change."""
import dataclasses
from pathlib import Path

import pytest

from eposenet_core.commands.train import build_parser, parse_run_args
from eposenet_core.training.config import RESUME_FIELDS, TrainConfig


def test_the_config_has_exactly_the_command_lines_options():
    destinations = {action.dest for action in build_parser()._actions if action.dest != "help"}
    assert destinations == {f.name for f in dataclasses.fields(TrainConfig)}


def test_the_config_is_frozen_and_resolves_the_default_head(tmp_path):
    config = parse_run_args(["--out", str(tmp_path), "--group-order", "4"])
    assert config.head == "equivariant" and config.mlp_dims == (1024, 2048)
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.lr = 1.0


def test_resume_may_change_when_and_where_a_run_runs_and_nothing_else(tmp_path):
    config = parse_run_args(["--out", str(tmp_path)])
    assert config.resumed({"epochs": 50, "device": "cpu"}).epochs == 50
    assert {"lr", "seed", "data", "width", "batch_size"}.isdisjoint(RESUME_FIELDS)
    with pytest.raises(ValueError, match=r"so DATA, --lr cannot change; only --out, --epochs"):
        config.resumed({"lr": 1e-4, "data": Path("x")})


def test_the_checkpoint_keeps_every_field_but_resume_with_absolute_paths(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    stored = parse_run_args(["scene", "--out", "run"]).to_checkpoint()
    assert set(stored) == {f.name for f in dataclasses.fields(TrainConfig)} - {"resume"}
    assert stored["data"] == str(tmp_path / "scene") and stored["out"] == str(tmp_path / "run")
    assert TrainConfig.from_options({**stored, "resume": None}) == parse_run_args(
        [str(tmp_path / "scene"), "--out", str(tmp_path / "run")])


def test_the_default_length_is_counted_in_optimiser_steps(tmp_path):
    """300 frames in batches of 32 get the steps 30 epochs of 4000 frames would; large data keeps 30 epochs;
    a given --epochs is kept."""
    from eposenet_core.training.schedule import DEFAULT_STEPS, default_epochs, with_length

    assert default_epochs(263, 32) == 167 and 167 * 9 >= DEFAULT_STEPS > 166 * 9  # 9 steps an epoch
    assert default_epochs(4000, 32) == 30
    assert default_epochs(1, 32) == DEFAULT_STEPS
    config = parse_run_args(["--out", str(tmp_path)])
    assert config.epochs is None
    assert with_length(config, 263).epochs == 167
    assert with_length(parse_run_args(["--out", str(tmp_path), "--epochs", "5"]), 263).epochs == 5


def test_dataloader_workers_default_to_zero_on_the_cpu_and_two_on_a_gpu(tmp_path):
    import torch

    from eposenet_core.training.trainer import default_workers

    assert parse_run_args(["--out", str(tmp_path)]).workers is None
    assert default_workers(torch.device("cpu")) == 0 and default_workers(torch.device("cuda", 0)) == 2


def test_the_kernels_default_to_e2wrn_where_the_group_turns_by_less_than_90_degrees(tmp_path):
    """5x5 block convolutions for N > 4 (bench/short_run.py), 3x3 below and for the torchvision backbone;
    a given --kernels is kept."""
    def kernels(*options: str) -> str:
        return parse_run_args(["--out", str(tmp_path), *options]).kernels

    assert kernels() == "e2wrn" and kernels("--group-order", "16") == "e2wrn"
    assert kernels("--group-order", "4") == "resnet" and kernels("--group-order", "1") == "resnet"
    assert kernels("--backbone", "resnet18") == "resnet"
    assert kernels("--kernels", "resnet") == "resnet" and kernels("--group-order", "4", "--kernels", "e2wrn") == "e2wrn"
