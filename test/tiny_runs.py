"""Tiny training runs shared by the trainer tests: the options, the run, and comparing parameters."""
from pathlib import Path

from cli_harness import run_command

from eposenet_core.runtime.checkpoint import load_checkpoint

TINY_ARGS = ["--scene-seed", "3", "--synthetic-size", "40", "24", "--train-frames", "32", "--test-frames", "8",
             "--image-size", "24", "--crop-size", "17", "--width", "0.125", "--mlp-dims", "16", "16",
             "--batch-size", "4", "--lr", "1e-3", "--quiet", "--num-threads", "1",
             # in the test process: DataLoader workers would fork it every epoch (test_distributed keeps them)
             "--workers", "0"]


def train(args):
    """eposenet-train with ``args``, in this process (test/cli_harness.py)."""
    return run_command("train", args)


def final_parameters(run_dir: Path):
    return load_checkpoint(run_dir / "last.ckpt")["model"]


def max_difference(a, b):
    return max(float((a[k].double() - b[k].double()).abs().max()) for k in a)
