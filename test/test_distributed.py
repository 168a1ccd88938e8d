"""torchrun + DistributedDataParallel on CPU (gloo, 2 processes): sharding, first-step equality, resume
(a rank that dies: test_distributed_failure.py)."""
import os
import subprocess

import pytest
import torch
from cli_harness import run_command
from distributed_harness import TINY, TORCHRUN

from eposenet_core.runtime.checkpoint import load_checkpoint
from eposenet_core.training.distributed import DistributedBatchNorm, shard_indices, synchronize_batch_norm
from eposenet_core.models.epose_net import EPoseNet, ModelConfig


def single(out, *extra):
    return run_command("train", [*TINY, "--out", out, *extra])


def torchrun(out, *extra, nproc=2):
    cmd = [TORCHRUN, "--standalone", f"--nproc_per_node={nproc}", "-m", "eposenet_core.commands.train", *TINY,
           "--out", str(out), *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, OMP_NUM_THREADS="1"))


def parameters(run):
    return load_checkpoint(run / "last.ckpt")["model"]


def max_difference(a, b):
    return max(float((a[k].double() - b[k].double()).abs().max()) for k in a if a[k].is_floating_point())


def first_global_batch(n, world, seed, local_batch, shard=shard_indices):
    return sorted(i for rank in range(world) for i in shard(n, world, rank, seed, 0)[:local_batch])


def test_global_batches_do_not_depend_on_the_process_count():
    one = first_global_batch(40, 1, 0, 8)
    assert first_global_batch(40, 2, 0, 4) == one
    assert first_global_batch(40, 4, 0, 2) == one


def test_the_batch_check_catches_a_wrong_sharding():
    def contiguous(n, world, rank, seed, epoch):  # each rank shuffles its own contiguous block
        block = shard_indices(n, 1, 0, seed, epoch)
        return block[rank * n // world:(rank + 1) * n // world]

    assert first_global_batch(40, 2, 0, 4, shard=contiguous) != first_global_batch(40, 1, 0, 8)


def test_distributed_batch_norm_is_plain_batch_norm_in_one_process():
    torch.manual_seed(0)
    model = EPoseNet(ModelConfig(group_order=4, width=0.25, mlp_dims=(8, 8)))
    reference = EPoseNet(ModelConfig(group_order=4, width=0.25, mlp_dims=(8, 8)))
    reference.load_state_dict(model.state_dict())
    assert synchronize_batch_norm(model) > 10
    assert any(isinstance(m, DistributedBatchNorm) for m in model.modules())
    x = torch.rand(3, 3, 33, 33)
    assert torch.allclose(model(x)[0], reference(x)[0], atol=1e-6)
    assert set(model.state_dict()) == set(reference.state_dict())


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("dist")
    alone = single(base / "single", "--epochs", "1")
    assert alone.returncode == 0, alone.stderr
    pair = torchrun(base / "pair", "--epochs", "1")
    assert pair.returncode == 0, pair.stderr[-3000:]
    return base


def test_two_processes_match_one_process_after_the_first_epoch(runs):
    difference = max_difference(parameters(runs / "pair"), parameters(runs / "single"))
    print(f"max |parameter difference| after 2 optimiser steps, 2 processes vs 1: {difference:.2e}")
    # float32 reduction order: 1.3e-5 on an AMD EPYC, below 1e-5 on a Xeon; the broken case below is 0.14
    assert difference < 1e-4


def test_per_process_batch_norm_statistics_break_the_equality(runs, tmp_path):
    """Proof that the comparison above can fail: without synchronised BatchNorm it does."""
    result = torchrun(tmp_path / "unsynced", "--epochs", "1", "--no-sync-bn")
    assert result.returncode == 0, result.stderr[-3000:]
    difference = max_difference(parameters(tmp_path / "unsynced"), parameters(runs / "single"))
    print(f"max |parameter difference| with per-process BatchNorm statistics: {difference:.2e}")
    assert difference > 1e-2


def test_two_process_run_writes_one_checkpoint_that_eval_loads(runs, tmp_path):
    run = runs / "pair"
    assert sorted(p.name for p in run.glob("*.ckpt")) == ["best.ckpt", "last.ckpt"]
    log = (run / "log.csv").read_text().splitlines()
    assert len(log) == 2  # header + one epoch, written once (rank 0 only)
    result = run_command("evaluate", [run, "--out", tmp_path / "e", *TINY[2:11]])
    assert result.returncode == 0, result.stderr


def test_resume_a_two_process_run_with_one_process(runs, tmp_path):
    import shutil
    run = tmp_path / "resumed"
    shutil.copytree(runs / "pair", run)
    result = run_command("train", ["--resume", run, "--epochs", "2"])
    assert result.returncode == 0, result.stderr
    assert load_checkpoint(run / "last.ckpt")["epoch"] == 2


def test_seed_studies_do_not_share_shuffles():
    """Seed s + 1 at epoch e must not shuffle like seed s at epoch e + 1 (torch seeds with seed + epoch)."""
    assert shard_indices(200, 1, 0, seed=1, epoch=0) != shard_indices(200, 1, 0, seed=0, epoch=1)
    raw = torch.utils.data.DistributedSampler(range(200), 1, 0, shuffle=True, seed=1)
    later = torch.utils.data.DistributedSampler(range(200), 1, 0, shuffle=True, seed=0)
    later.set_epoch(1)
    assert list(raw) == list(later)  # what passing the seed straight through would have given


def test_each_cuda_rank_selects_its_own_gpu_before_joining(monkeypatch):
    """Under torchrun on GPUs: set_device(local_rank) first, and the group is bound to that device."""
    from eposenet_core.training import distributed

    calls = []
    monkeypatch.setattr(distributed.torch.cuda, "set_device", lambda index: calls.append(("set_device", index)))
    monkeypatch.setattr(distributed.dist, "init_process_group",
                        lambda **kwargs: calls.append(("init", kwargs["backend"], kwargs.get("device_id"))))
    monkeypatch.setattr(distributed.dist, "is_initialized", lambda: False)
    distributed.DistContext(rank=3, world_size=4, local_rank=1).initialise(torch.device("cuda"), 60.0)
    assert calls == [("set_device", 1), ("init", "nccl", torch.device("cuda", 1))]
    calls.clear()
    distributed.DistContext(rank=1, world_size=2, local_rank=1).initialise(torch.device("cpu"), 60.0)
    assert calls == [("init", "gloo", None)]
