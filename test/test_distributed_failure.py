"""torchrun on CPU: a rank that dies ends the whole run with an error instead of leaving the other waiting.

Its own module (its run is the longest of the distributed tests), so pytest-xdist can run it beside them.
"""
import os
import signal
import subprocess
import time

from distributed_harness import TINY, TORCHRUN


def test_killing_one_rank_ends_the_whole_run_with_an_error(tmp_path):
    out = tmp_path / "killed"
    cmd = [TORCHRUN, "--standalone", "--nproc_per_node=2", "-m", "eposenet_core.commands.train", *TINY,
           "--out", str(out), "--epochs", "50", "--dist-timeout", "60"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=dict(os.environ, OMP_NUM_THREADS="1"))
    deadline = time.time() + 240
    while time.time() < deadline and not (out / "last.ckpt").exists():
        time.sleep(0.2)
    assert (out / "last.ckpt").exists(), "training never reached its first checkpoint"
    workers = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
    assert len(workers) == 2
    os.kill(int(workers[-1]), signal.SIGKILL)
    started = time.time()
    output, _ = proc.communicate(timeout=180)
    assert proc.returncode != 0
    assert time.time() - started < 120
    assert "Signal 9 (SIGKILL)" in output or "exitcode" in output
