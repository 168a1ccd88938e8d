"""eposenet commands run inside the test process, captured the way a subprocess would be.

A subprocess spends seconds importing torch and escnn before it does anything;
the suite runs a few dozen commands, so tests call ``cli()`` here unless the
process boundary is what they test (a SIGKILL, torchrun, a torch-free import).
"""
import contextlib
import importlib
import io
import logging
import subprocess
from typing import Sequence

import torch


def run_command(name: str, argv: Sequence[str]) -> subprocess.CompletedProcess:
    """``eposenet_core.commands.NAME``'s cli(argv): its exit code, what it printed and what it logged."""
    cli = importlib.import_module(f"eposenet_core.commands.{name}").cli
    out, err = io.StringIO(), io.StringIO()
    handler = logging.StreamHandler(err)
    root = logging.getLogger()
    level, threads = root.level, torch.get_num_threads()
    root.addHandler(handler)
    root.setLevel(logging.INFO)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = cli([str(a) for a in argv])
            except SystemExit as exc:  # argparse's usage errors
                code = exc.code if isinstance(exc.code, int) else 1
    finally:
        root.removeHandler(handler)
        root.setLevel(level)
        torch.set_num_threads(threads)  # --num-threads must not leak into later tests
    return subprocess.CompletedProcess(list(argv), code, out.getvalue(), err.getvalue())
