"""evo, the trajectory evaluation users judge localizers with, run with its default settings on what eposenet
writes: a replay output bag and the TUM files of replay and eposenet-eval. Its APE without alignment must be
eposenet's own position errors."""
import csv
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cli_harness import run_command
from test_replay import run_replay
from tiny_runs import TINY_ARGS

EVO_APE = str(Path(sys.executable).parent / "evo_ape")
STATISTICS = ("max", "mean", "median", "min")


def evo_ape(tmp_path, *args):
    """evo_ape's statistics (metres) as it prints them; it keeps its settings under HOME, so HOME is a
    fresh folder."""
    home = tmp_path / "home"
    home.mkdir(exist_ok=True)
    result = subprocess.run([EVO_APE, *map(str, args)], capture_output=True, text=True, timeout=120,
                            env=dict(os.environ, HOME=str(home), MPLBACKEND="Agg"))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "(not aligned)" in result.stdout
    return {name: float(re.search(rf"^\s*{name}\s+([0-9.eE+-]+)$", result.stdout, re.M).group(1))
            for name in STATISTICS}


def own_statistics(errors_csv):
    with open(errors_csv) as stream:
        errors = np.array([float(row["position_error_m"]) for row in csv.DictReader(stream)])
    return {"max": errors.max(), "mean": errors.mean(), "median": np.median(errors), "min": errors.min()}


def assert_equal_statistics(evo, own):
    assert evo == pytest.approx(own, abs=2e-6), (evo, own)


@pytest.fixture(scope="module")
def replayed(tmp_path_factory, synth_bags, tiny_model):
    folder = tmp_path_factory.mktemp("replay")
    result = run_replay(synth_bags / "test", "--image-topic", "/camera/image_raw", "--gt-topic",
                        "/ground_truth/pose", "--out", folder / "out", "--offline", "--model", tiny_model)
    assert result.returncode == 0, result.stderr
    return folder


def test_evo_on_the_replay_bag_gives_replays_errors(replayed, tmp_path):
    evo = evo_ape(tmp_path, "bag2", replayed / "out", "/eposenet/ground_truth_at_image", "/eposenet/pose")
    assert_equal_statistics(evo, own_statistics(replayed / "errors.csv"))


def test_evo_on_the_replay_tum_files_gives_replays_errors(replayed, tmp_path):
    evo = evo_ape(tmp_path, "tum", replayed / "ground_truth.tum", replayed / "estimate.tum")
    assert_equal_statistics(evo, own_statistics(replayed / "errors.csv"))


def test_evo_on_eval_tum_files_gives_evals_errors(tmp_path, tiny_model):
    out = tmp_path / "eval"
    result = run_command("evaluate", [tiny_model, "--out", out, *TINY_ARGS[:9]])
    assert result.returncode == 0, result.stderr
    evo = evo_ape(tmp_path, "tum", out / "ground_truth.tum", out / "estimate.tum")
    assert_equal_statistics(evo, own_statistics(out / "errors.csv"))
    shifted = tmp_path / "shifted.tum"  # a ground truth 0.1 m off must show in evo's errors: the check can fail
    rows = [line.split() for line in (out / "ground_truth.tum").read_text().splitlines()]
    shifted.write_text("".join(f"{r[0]} {float(r[1]) + 0.1:.9f} {' '.join(r[2:])}\n" for r in rows))
    assert evo_ape(tmp_path, "tum", shifted, out / "estimate.tum") != pytest.approx(
        own_statistics(out / "errors.csv"), abs=2e-6)
