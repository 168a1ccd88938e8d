"""What the torchrun tests share: the torchrun next to this Python and a tiny two-step training run."""
import sys
from pathlib import Path

TORCHRUN = str(Path(sys.executable).parent / "torchrun")
# 24 frames in 8 loops, the last of each held out for validation (--val-split tail), and a global batch of 8:
# the first epoch is two optimiser steps, each split evenly over two processes.
TINY = ["--val-split", "tail", "--scene-seed", "3", "--synthetic-size", "40", "24", "--train-frames", "24",
        "--test-frames", "6",
        "--image-size", "24", "--crop-size", "17", "--width", "0.125", "--mlp-dims", "16", "16",
        "--batch-size", "8", "--lr", "1e-3", "--quiet", "--num-threads", "1",
        # the paper's head: the equivariant head's atan2 turns the reduction-order noise of two processes
        # into ~1e-4 after two steps, which would hide the sync-BN check of test_distributed
        "--head", "mlp"]
