"""The trainer end to end on one shared run: resume after SIGKILL, export, eval, options a resume may change.

Tests that train runs of their own are in test_training_runs.py, so pytest-xdist can run the two modules side
by side (Makefile: loadscope keeps each module, and its shared run, on one worker)."""
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from cli_harness import run_command
from tiny_runs import TINY_ARGS, final_parameters, max_difference, train

from eposenet_core.runtime.checkpoint import load_checkpoint, save_checkpoint


def save_as_version_1(path: Path, payload) -> None:
    """``payload`` written the way eposenet wrote checkpoints before the migration (runtime/migration.py)."""
    payload = {k: v for k, v in payload.items() if k != "migrated"}
    torch.save({**payload, "kind": "eposenet-checkpoint", "version": 1}, path)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    run = tmp_path_factory.mktemp("runs") / "straight"
    result = train([*TINY_ARGS, "--epochs", "4", "--out", str(run)])
    assert result.returncode == 0, result.stderr
    return run


def test_run_writes_checkpoints_logs_and_curves(uninterrupted):
    for name in ("last.ckpt", "best.ckpt", "log.csv", "log.json", "curves.png"):
        assert (uninterrupted / name).is_file(), name
    log = json.loads((uninterrupted / "log.json").read_text())
    assert [row["epoch"] for row in log] == [1, 2, 3, 4]
    assert {"train_loss", "val_median_position_m", "val_median_orientation_deg", "images_per_s"} <= set(log[0])
    assert not list(uninterrupted.glob("*.tmp"))


def test_resume_after_sigkill_equals_the_uninterrupted_run(tmp_path, uninterrupted):
    run = tmp_path / "killed"
    cmd = [sys.executable, "-m", "eposenet_core.commands.train", *TINY_ARGS, "--epochs", "4", "--out", str(run)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if (run / "log.json").exists() and len(json.loads((run / "log.json").read_text() or "[]")) >= 1:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    epochs_done = load_checkpoint(run / "last.ckpt")["epoch"]
    assert 1 <= epochs_done < 4

    result = train(["--resume", str(run)])
    assert result.returncode == 0, result.stderr
    log = json.loads((run / "log.json").read_text())
    assert [row["epoch"] for row in log] == [1, 2, 3, 4]
    assert load_checkpoint(run / "last.ckpt")["epoch"] == 4
    assert max_difference(final_parameters(run), final_parameters(uninterrupted)) < 1e-6


def test_equality_check_detects_a_different_run(tmp_path, uninterrupted):
    """The comparison above can fail: another seed ends with different parameters."""
    run = tmp_path / "other-seed"
    assert train([*TINY_ARGS, "--epochs", "4", "--seed", "1", "--out", str(run)]).returncode == 0
    assert max_difference(final_parameters(run), final_parameters(uninterrupted)) > 1e-3


def test_resume_can_extend_the_epoch_count(tmp_path, uninterrupted):
    import shutil
    run = tmp_path / "extended"
    shutil.copytree(uninterrupted, run)
    assert train(["--resume", str(run), "--epochs", "5"]).returncode == 0
    assert load_checkpoint(run / "last.ckpt")["epoch"] == 5


def test_refuses_to_overwrite_a_run(uninterrupted):
    result = train([*TINY_ARGS, "--epochs", "1", "--out", str(uninterrupted)])
    assert result.returncode == 2
    assert "already holds a run" in result.stderr and "Traceback" not in result.stderr


def test_truncated_checkpoint_gives_one_line_from_the_cli(tmp_path, uninterrupted):
    broken = tmp_path / "broken.ckpt"
    data = (uninterrupted / "last.ckpt").read_bytes()
    broken.write_bytes(data[: len(data) // 3])
    result = run_command("evaluate", [broken, "--out", tmp_path / "eval"])
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "broken.ckpt" in result.stderr


def test_export_cli_writes_an_onnx_model_that_runs_without_torch_and_matches(tmp_path, uninterrupted):
    from eposenet_core.runtime.model_files import model_from_checkpoint

    model_file = tmp_path / "model.onnx"
    result = run_command("export", [uninterrupted, "-o", model_file])  # with retrieval data, the default
    assert result.returncode == 0, result.stderr
    assert "max abs difference to the checkpoint" in result.stdout
    # the built-in scene records no intrinsics: the default map is left out, and the export says why
    assert "no localization map: this data records no camera intrinsics" in result.stdout
    assert not (tmp_path / "model.map.npz").exists()
    x = np.random.default_rng(1).random((3, 3, 17, 17), dtype=np.float32)
    np.save(tmp_path / "x.npy", x)
    code = ("import sys, json; sys.modules['torch'] = None; sys.modules['escnn'] = None\n"
            "import numpy as np\nfrom eposenet_core.runtime.loader import load_pose_model\n"
            f"m = load_pose_model({str(model_file)!r}); x = np.load({str(tmp_path / 'x.npy')!r})\n"
            f"t, q, _ = m.predict_variants(x, x)['regression']\n"
            f"np.save({str(tmp_path / 't.npy')!r}, t); np.save({str(tmp_path / 'q.npy')!r}, q)\n"
            "print(m.metadata['group_order'], m.metadata['format'], m.metadata['retrieval']['frames'])\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "8 eposenet-onnx 28"  # the database: the 28 training frames, not validation's 4
    model, _ = model_from_checkpoint(load_checkpoint(uninterrupted))
    with torch.no_grad():
        t_ref, q_ref = model(torch.from_numpy(x))
    assert np.abs(np.load(tmp_path / "t.npy") - t_ref.numpy()).max() < 1e-4
    assert np.abs(np.load(tmp_path / "q.npy") - q_ref.numpy()).max() < 1e-4


def test_export_without_the_training_data_says_to_pass_no_retrieval(tmp_path, uninterrupted):
    payload = load_checkpoint(uninterrupted / "last.ckpt")
    moved = tmp_path / "moved.ckpt"
    save_checkpoint(moved, {**payload, "args": {**payload["args"], "data": str(tmp_path / "gone")}})
    result = run_command("export", [moved, "-o", tmp_path / "model.onnx"])
    assert result.returncode == 2 and result.stderr.strip().count("\n") == 0
    assert "--no-retrieval" in result.stderr and not (tmp_path / "model.onnx").exists()
    assert run_command("export", [moved, "-o", tmp_path / "model.onnx", "--no-retrieval"]).returncode == 0
    result = run_command("export", [moved, "-o", tmp_path / "model.onnx", "--no-retrieval", "--fusion-weights",
                                    "correlated"])
    assert result.returncode == 2 and "--fusion-weights shapes the retrieval fusion" in result.stderr
    result = run_command("export", [moved, "-o", tmp_path / "model.onnx", "--no-retrieval", "--sigma-bins", "3"])
    assert result.returncode == 2 and "--sigma-bins calibrates the retrieval-refined sigma" in result.stderr
    result = run_command("export", [moved, "-o", tmp_path / "model.onnx", "--no-retrieval", "--lookup-gate", "30"])
    assert result.returncode == 2 and "--lookup-gate shapes the retrieval fusion" in result.stderr
    result = run_command("export", [moved, "-o", tmp_path / "model.onnx", "--lookup-gate", "200"])
    assert result.returncode == 2 and "--lookup-gate must lie in (0, 180] deg, not 200" in result.stderr


def test_export_refuses_sigma_bins_for_a_model_without_sigma(tmp_path, uninterrupted):
    result = run_command("export", [uninterrupted / "last.ckpt", "-o", tmp_path / "model.onnx", "--sigma-bins", "3"])
    assert result.returncode == 2 and result.stderr.strip().count("\n") == 0
    assert "this model predicts none (train it with --uncertainty)" in result.stderr
    assert not (tmp_path / "model.onnx").exists()


def test_eval_gives_the_same_errors_on_the_onnx_file_and_the_checkpoint(tmp_path, uninterrupted):
    model_file = tmp_path / "model.onnx"
    assert run_command("export", [uninterrupted, "-o", model_file]).returncode == 0
    summaries = []
    for model in (uninterrupted, model_file):
        out = tmp_path / f"eval-{model.name}"
        result = run_command("evaluate", [model, "--out", out, *TINY_ARGS[:9]])
        assert result.returncode == 0, result.stderr
        summaries.append(json.loads((out / "summary.json").read_text()))
    regression = [summary["variants"]["regression"] for summary in summaries]
    for key in ("median_position_m", "median_orientation_deg", "mean_position_m"):
        assert regression[0][key] == pytest.approx(regression[1][key], abs=1e-4)
    # the file answers the refined pose, and eval shows the three answers beside both baselines
    assert summaries[0]["answer"] == "regression" and summaries[1]["answer"] == "refined"
    assert set(summaries[1]["variants"]) == {"regression", "lookup", "refined"}
    assert set(summaries[1]["baselines"]) == {"mean training pose", "nearest neighbour (16x12 px)"}


def test_torchscript_files_load_only_when_allowed(tmp_path, uninterrupted):
    """TorchScript is code: eval refuses it unless --allow-torchscript is given."""
    model_file = tmp_path / "model.pt"
    assert run_command("export", [uninterrupted, "-o", model_file, "--format", "torchscript"]).returncode == 0
    base = [model_file, *TINY_ARGS[:9]]
    refused = run_command("evaluate", [*base, "--out", tmp_path / "a"])
    assert refused.returncode == 2 and "TorchScript file, which is code" in refused.stderr
    assert refused.stderr.strip().count("\n") == 0
    allowed = run_command("evaluate", [*base, "--out", tmp_path / "b", "--allow-torchscript"])
    assert allowed.returncode == 0, allowed.stderr


def test_resume_applies_run_time_flags_and_refuses_the_rest(tmp_path, uninterrupted):
    import shutil

    from eposenet_core.commands.train import parse_run_args

    args = parse_run_args(["--resume", str(uninterrupted), "--epochs", "6", "--time-budget", "30", "--device",
                           "cpu", "--num-threads", "1", "--quiet"])
    assert (args.epochs, args.time_budget, args.device, args.num_threads, args.quiet) == (6, 30.0, "cpu", 1, True)
    assert args.lr == 1e-3 and args.width == 0.125  # as the run was made
    run = tmp_path / "refused"
    shutil.copytree(uninterrupted, run)
    before = (run / "last.ckpt").read_bytes()
    for flag in (["--lr", "5e-4"], ["--width=0.5"], ["--head", "equivariant"]):
        result = train(["--resume", str(run), *flag])
        assert result.returncode == 2, flag
        assert "cannot change" in result.stderr and flag[0].split("=")[0] in result.stderr
        assert result.stderr.strip().count("\n") == 0
    assert (run / "last.ckpt").read_bytes() == before


def test_validation_is_held_out_of_the_training_data_and_never_the_test_split(uninterrupted):
    """best.ckpt is chosen on a whole held-out training loop (a route the training never took): no test
    frame takes part."""
    from eposenet_core.data.datasets import open_dataset
    from eposenet_core.commands.common import dataset_options
    from eposenet_core.commands.train import build_parser, load_splits

    args = build_parser().parse_args([*TINY_ARGS, "--out", "unused"])
    splits = load_splits(args)
    options = dataset_options(args)
    train, test = open_dataset(None, "train", options), open_dataset(None, "test", options)
    assert len(splits.train) + len(splits.val) == len(train)

    def rows_in(a, b):
        return [bool(np.any(np.all(np.isclose(b, row), axis=1))) for row in a]

    assert all(rows_in(splits.val.positions, train.positions))
    assert not any(rows_in(splits.val.positions, test.positions))
    assert not any(rows_in(splits.val.positions, splits.train.positions))
    # eight training loops of 4 frames: the last loop is held out whole
    assert len(splits.val) == 4
    assert set(splits.val.sequence_ids.tolist()) == {7} and 7 not in set(splits.train.sequence_ids.tolist())
    best = load_checkpoint(uninterrupted / "best.ckpt")
    assert best["data_summary"]["val"]["frames"] == 4 and best["data_summary"]["train"]["frames"] == 28
    assert best["selection"]["criterion"].startswith("val_score")


def test_a_run_saved_with_the_old_cosine_scheduler_still_resumes(tmp_path, uninterrupted):
    import shutil
    run = tmp_path / "old"
    shutil.copytree(uninterrupted, run)
    payload = load_checkpoint(run / "last.ckpt")
    optimizer = torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], lr=1e-3)
    old = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=4)
    payload["scheduler"] = {**old.state_dict(), "last_epoch": 4}
    save_as_version_1(run / "last.ckpt", payload)
    result = train(["--resume", str(run), "--epochs", "5"])
    assert result.returncode == 0, result.stderr
    assert load_checkpoint(run / "last.ckpt")["epoch"] == 5


def test_resume_refuses_abbreviated_options(tmp_path, uninterrupted):
    """--epoch would otherwise parse as --epochs without counting as given."""
    result = train(["--resume", str(uninterrupted), "--epoch", "6"])
    assert result.returncode == 2 and "--epoch" in result.stderr


def test_resuming_a_run_from_before_held_out_validation_chooses_best_anew(tmp_path, uninterrupted):
    import shutil
    run = tmp_path / "before"
    shutil.copytree(uninterrupted, run)
    payload = load_checkpoint(run / "last.ckpt")
    del payload["args"]["val_fraction"]
    payload["best"] = 0.0  # a test-split figure no held-out error could beat
    save_as_version_1(run / "last.ckpt", payload)
    result = train(["--resume", str(run), "--epochs", "5"])
    assert result.returncode == 0, result.stderr
    assert "chosen anew" in result.stderr
    assert load_checkpoint(run / "best.ckpt")["epoch"] == 5
