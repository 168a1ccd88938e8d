"""The trainer end to end: resume after SIGKILL, checkpoint safety, learning beyond the mean pose."""
import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from cli_harness import run_command

from eposenet_core.runtime.checkpoint import CheckpointError, load_checkpoint, save_checkpoint

# one pytest-xdist worker runs this module, so its module-scoped runs are trained once (Makefile: loadgroup)
pytestmark = pytest.mark.xdist_group("training-runs")
TINY_ARGS = ["--scene-seed", "3", "--synthetic-size", "40", "24", "--train-frames", "48", "--test-frames", "8",
             "--image-size", "24", "--crop-size", "17", "--width", "0.125", "--mlp-dims", "16", "16",
             "--batch-size", "4", "--lr", "1e-3", "--quiet", "--num-threads", "1"]


def train(args):
    return run_command("train", args)


def final_parameters(run_dir: Path):
    return load_checkpoint(run_dir / "last.ckpt")["model"]


def save_as_version_1(path: Path, payload) -> None:
    """``payload`` written the way eposenet wrote checkpoints before the migration (runtime/migration.py)."""
    payload = {k: v for k, v in payload.items() if k != "migrated"}
    torch.save({**payload, "kind": "eposenet-checkpoint", "version": 1}, path)


def max_difference(a, b):
    return max(float((a[k].double() - b[k].double()).abs().max()) for k in a)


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


class Exploit:
    def __reduce__(self):
        return (os.system, ("touch EXPLOITED",))


def test_tampered_checkpoint_is_refused_without_running_its_code(tmp_path):
    path = tmp_path / "evil.ckpt"
    torch.save({"kind": "eposenet-checkpoint", "version": 1, "payload": Exploit()}, path)
    os.chdir(tmp_path)
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(path)
    assert not (tmp_path / "EXPLOITED").exists()
    # and pickle itself would have run it: the check guards a real hazard
    pickle.loads(pickle.dumps(Exploit()))
    assert (tmp_path / "EXPLOITED").exists()


def test_truncated_checkpoint_gives_one_line_from_the_cli(tmp_path, uninterrupted):
    broken = tmp_path / "broken.ckpt"
    data = (uninterrupted / "last.ckpt").read_bytes()
    broken.write_bytes(data[: len(data) // 3])
    result = run_command("evaluate", [broken, "--out", tmp_path / "eval"])
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "broken.ckpt" in result.stderr


def test_atomic_save_keeps_the_previous_file_when_writing_fails(tmp_path):
    path = tmp_path / "last.ckpt"
    save_checkpoint(path, {"value": torch.tensor([1.0])})

    class Unsaveable:
        def __reduce__(self):
            raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        save_checkpoint(path, {"value": Unsaveable()})
    assert float(load_checkpoint(path)["value"]) == 1.0
    assert not list(tmp_path.glob("*.tmp"))


def test_tiny_synthetic_run_beats_the_mean_pose(tmp_path):
    run = tmp_path / "learn"
    args = ["--scene-seed", "0", "--synthetic-size", "64", "48", "--train-frames", "240", "--test-frames", "40",
            "--image-size", "36", "--crop-size", "33", "--width", "0.25", "--mlp-dims", "64", "128",
            "--batch-size", "16", "--lr", "2e-3", "--lr-schedule", "cosine", "--epochs", "12", "--quiet",
            "--head", "mlp",  # the equivariant head learns its roll phase first and needs more than 12 epochs
            # a whole held-out loop (the default split) picks checkpoints for a route 12 epochs do not reach
            "--val-split", "tail"]
    assert train([*args, "--out", str(run)]).returncode == 0
    out = tmp_path / "eval"
    result = run_command("evaluate", [run, "--out", out, *args[:9]])
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    baseline = summary["mean_pose_baseline"]
    print(result.stdout)
    assert summary["n_frames"] == 40
    assert summary["median_position_m"] < 0.7 * baseline["median_position_m"]
    assert summary["median_orientation_deg"] < 0.7 * baseline["median_orientation_deg"]
    for name in ("errors.csv", "trajectory.png", "error_cdf.png"):
        assert (out / name).is_file()
    assert np.isfinite(summary["mean_position_m"])


def test_export_cli_writes_an_onnx_model_that_runs_without_torch_and_matches(tmp_path, uninterrupted):
    from eposenet_core.runtime.model_files import model_from_checkpoint

    model_file = tmp_path / "model.onnx"
    result = run_command("export", [uninterrupted, "-o", model_file, "--retrieval"])
    assert result.returncode == 0, result.stderr
    assert "max abs difference to the checkpoint" in result.stdout
    x = np.random.default_rng(1).random((3, 3, 17, 17), dtype=np.float32)
    np.save(tmp_path / "x.npy", x)
    code = ("import sys, json; sys.modules['torch'] = None; sys.modules['escnn'] = None\n"
            "import numpy as np\nfrom eposenet_core.runtime.loader import load_pose_model\n"
            f"m = load_pose_model({str(model_file)!r})\n"
            f"t, q, _ = m.predict_variants(np.load({str(tmp_path / 'x.npy')!r}))['regression']\n"
            f"np.save({str(tmp_path / 't.npy')!r}, t); np.save({str(tmp_path / 'q.npy')!r}, q)\n"
            "print(m.metadata['group_order'], m.metadata['format'], m.metadata['retrieval']['frames'])\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "8 eposenet-onnx 48"  # the database: all 48 training frames, validation too
    model, _ = model_from_checkpoint(load_checkpoint(uninterrupted))
    with torch.no_grad():
        t_ref, q_ref = model(torch.from_numpy(x))
    assert np.abs(np.load(tmp_path / "t.npy") - t_ref.numpy()).max() < 1e-4
    assert np.abs(np.load(tmp_path / "q.npy") - q_ref.numpy()).max() < 1e-4


def test_eval_gives_the_same_errors_on_the_onnx_file_and_the_checkpoint(tmp_path, uninterrupted):
    model_file = tmp_path / "model.onnx"
    assert run_command("export", [uninterrupted, "-o", model_file, "--retrieval"]).returncode == 0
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


def test_train_fraction_keeps_evenly_spaced_frames():
    from eposenet_core.commands.train import build_parser, load_splits

    args = build_parser().parse_args([*TINY_ARGS, "--out", "unused", "--train-fraction", "0.25"])
    splits = load_splits(args)
    assert len(splits.train) == 10 and len(splits.val) == 6  # a quarter of 42; the last loop held out
    full = load_splits(build_parser().parse_args([*TINY_ARGS, "--out", "unused"]))
    assert np.allclose(splits.train.positions[0], full.train.positions[0])
    assert np.allclose(splits.train.positions[-1], full.train.positions[-1])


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


def test_a_run_stopped_by_its_time_budget_resumes(tmp_path):
    run = tmp_path / "budget"
    assert train([*TINY_ARGS, "--epochs", "3", "--time-budget", "0.001", "--out", str(run)]).returncode == 0
    assert load_checkpoint(run / "last.ckpt")["epoch"] == 1
    assert train(["--resume", str(run), "--time-budget", "0.001"]).returncode == 0
    assert load_checkpoint(run / "last.ckpt")["epoch"] == 2


def test_an_extended_cosine_schedule_continues_instead_of_restarting(tmp_path):
    import math
    run = tmp_path / "cosine"
    assert train([*TINY_ARGS, "--epochs", "2", "--lr-schedule", "cosine", "--out", str(run)]).returncode == 0
    assert train(["--resume", str(run), "--epochs", "4"]).returncode == 0
    lrs = [row["lr"] for row in json.loads((run / "log.json").read_text())]
    base = 1e-3
    # the first two epochs ran on the 2-epoch cosine, the rest on the 4-epoch one from epoch 2 on
    assert lrs[:2] == pytest.approx([base, base * 0.5])
    assert lrs[2:] == pytest.approx([base * 0.5 * (1 + math.cos(math.pi * e / 4)) for e in (2, 3)])
    assert min(lrs[2:]) > 0.1 * base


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
    # eight training loops of 6 frames: the last loop is held out whole
    assert len(splits.val) == 6
    assert set(splits.val.sequence_ids.tolist()) == {7} and 7 not in set(splits.train.sequence_ids.tolist())
    best = load_checkpoint(uninterrupted / "best.ckpt")
    assert best["data_summary"]["val"]["frames"] == 6 and best["data_summary"]["train"]["frames"] == 42
    assert best["selection"]["criterion"].startswith("val_score")


def test_val_data_validates_on_the_other_datas_training_frames(tmp_path):
    from eposenet_core.commands.train import build_parser, load_splits

    args = build_parser().parse_args([*TINY_ARGS, "--out", "unused", "--val-data", str(tmp_path)])
    (tmp_path / "TrainSplit.txt").write_text("sequence1\n")
    (tmp_path / "TestSplit.txt").write_text("sequence2\n")
    for sequence, stamp in ((1, "000000"), (2, "000001")):
        folder = tmp_path / f"seq-0{sequence}"
        folder.mkdir()
        import cv2
        cv2.imwrite(str(folder / f"frame-{stamp}.color.png"), np.zeros((24, 32, 3), np.uint8))
        (folder / f"frame-{stamp}.pose.txt").write_text("1 0 0 %d\n0 1 0 0\n0 0 1 0\n0 0 0 1\n" % sequence)
    splits = load_splits(args)
    assert len(splits.val) == 1 and splits.val.positions[0, 0] == 1.0  # sequence 1, the training split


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


def test_plateau_patience_stops_once_validation_stops_improving(tmp_path):
    """At a learning rate too small to move the weights, the validation error is flat from epoch 1:
    patience 1 stops after epoch 2 of 4; the same run without patience trains all 4."""
    flat = [*TINY_ARGS, "--epochs", "4", "--lr", "1e-12", "--workers", "0"]
    stopped = train([*flat, "--plateau-patience", "1", "--out", str(tmp_path / "stopped")])
    assert stopped.returncode == 0, stopped.stderr
    assert "validation plateau" in stopped.stderr
    assert load_checkpoint(tmp_path / "stopped" / "last.ckpt")["epoch"] == 2
    assert (tmp_path / "stopped" / "curves.png").is_file()
    full = train([*flat, "--out", str(tmp_path / "full")])
    assert full.returncode == 0, full.stderr
    assert load_checkpoint(tmp_path / "full" / "last.ckpt")["epoch"] == 4


def test_validate_every_checkpoints_every_k_epochs_and_counts_patience_in_epochs(tmp_path):
    """--validate-every 2 over 5 epochs validates after epochs 2, 4 and the last. With a (nearly) flat
    validation error, patience 2 stops 2 epochs after the best one: patience counts epochs, not validations
    (which would stop 4 epochs after it)."""
    flat = [*TINY_ARGS, "--lr", "1e-12", "--workers", "0", "--validate-every", "2"]
    every = tmp_path / "every"
    assert train([*flat, "--epochs", "5", "--out", str(every)]).returncode == 0
    assert [row["epoch"] for row in json.loads((every / "log.json").read_text())] == [2, 4, 5]
    assert load_checkpoint(every / "last.ckpt")["epoch"] == 5
    stopped = train([*flat, "--epochs", "16", "--plateau-patience", "2", "--out", str(tmp_path / "stopped")])
    assert "validation plateau" in stopped.stderr, stopped.stderr
    rows = json.loads((tmp_path / "stopped" / "log.json").read_text())
    best = min(rows, key=lambda row: row["val_score"])["epoch"]
    assert [row["epoch"] for row in rows] == list(range(2, best + 3, 2))
    assert load_checkpoint(tmp_path / "stopped" / "last.ckpt")["epoch"] == best + 2


def test_patience_counts_the_epochs_between_logged_rows(tmp_path):
    from eposenet_core.training.run_log import RunLog
    log = RunLog(tmp_path)
    assert log.epochs_without_improvement() == 0
    log.add({"epoch": 2, "val_score": 1.0})
    log.add({"epoch": 4, "val_score": 2.0})
    log.add({"epoch": 6, "val_score": 3.0})
    assert log.epochs_without_improvement() == 4  # a count of rows would say 2
    unscored = RunLog(tmp_path, [{"epoch": 2}, {"epoch": 4}], best=0.5)  # a migrated run's rows
    assert unscored.best == float("inf") and unscored.epochs_without_improvement() == 0


def test_the_ema_model_is_what_is_validated_saved_and_exported(tmp_path):
    from eposenet_core.commands.train import load_splits, run_options
    from eposenet_core.evaluation.inference import predict_dataset
    from eposenet_core.evaluation.metrics import PoseErrors
    from eposenet_core.runtime.model_files import load_torch_model
    from eposenet_core.runtime.loader import load_pose_model

    run = tmp_path / "ema"
    result = train([*TINY_ARGS, "--epochs", "2", "--ema", "0.5", "--workers", "0", "--out", str(run)])
    assert result.returncode == 0, result.stderr
    payload = load_checkpoint(run / "last.ckpt")
    assert payload["ema_steps"] == 2 * 11  # 42 training frames in batches of 4, per epoch
    assert max_difference(payload["model"], payload["training_model"]) > 1e-4
    splits = load_splits(run_options(payload))

    def val_median(checkpoint):
        prediction = predict_dataset(load_pose_model(checkpoint), splits.val)
        return PoseErrors.between(prediction.position, prediction.quaternion, splits.val.positions,
                                  splits.val.quaternions).summary()["median_position_m"]

    logged = json.loads((run / "log.json").read_text())[-1]["val_median_position_m"]
    assert val_median(run / "last.ckpt") == pytest.approx(logged, abs=1e-6)
    raw = tmp_path / "raw.ckpt"  # the same run's raw weights validate differently: the check can fail
    save_checkpoint(raw, {**payload, "model": payload["training_model"]})
    assert abs(val_median(raw) - logged) > 1e-4
    model_file = tmp_path / "model.onnx"
    export = run_command("export", [run / "last.ckpt", "-o", model_file])
    assert export.returncode == 0, export.stderr
    x = np.random.default_rng(0).random((2, 3, 17, 17), dtype=np.float32)
    exported = load_pose_model(model_file).predict(x).position
    assert np.abs(exported - load_torch_model(run / "last.ckpt").predict(x).position).max() < 1e-4
    assert np.abs(exported - load_torch_model(raw).predict(x).position).max() > 1e-4
