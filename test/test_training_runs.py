"""The trainer on runs of its own: checkpoint safety, a short run's default answer beyond the mean pose, the
schedule, the stop rules, validation data and the weight average."""
import json
import os
import pickle

import numpy as np
import pytest
import torch
from cli_harness import run_command
from tiny_runs import TINY_ARGS, max_difference, train

from eposenet_core.runtime.checkpoint import CheckpointError, load_checkpoint, save_checkpoint


class Exploit:
    def __reduce__(self):
        return (os.system, ("touch EXPLOITED",))


def test_tampered_checkpoint_is_refused_without_running_its_code(tmp_path, monkeypatch):
    path = tmp_path / "evil.ckpt"
    torch.save({"kind": "eposenet-checkpoint", "version": 1, "payload": Exploit()}, path)
    monkeypatch.chdir(tmp_path)  # restored after the test: the modules after it keep the repository folder
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(path)
    assert not (tmp_path / "EXPLOITED").exists()
    # and pickle itself would have run it: the check guards a real hazard
    pickle.loads(pickle.dumps(Exploit()))
    assert (tmp_path / "EXPLOITED").exists()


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


SHORT_DATA = ["--scene-seed", "0", "--synthetic-size", "64", "48", "--train-frames", "240", "--test-frames", "40"]


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """8 epochs of the default model (equivariant head) on 216 frames, shared by the learning tests: the one
    training run long enough to learn, so it is made once."""
    run = tmp_path_factory.mktemp("short") / "learn"
    args = [*SHORT_DATA, "--image-size", "36", "--crop-size", "33", "--width", "0.25", "--mlp-dims", "64", "128",
            "--batch-size", "16", "--lr", "2e-3", "--epochs", "8", "--quiet",
            # a whole held-out loop (the default split) picks checkpoints for a route 8 epochs do not reach
            "--val-split", "tail", "--workers", "0"]
    assert train([*args, "--out", str(run)]).returncode == 0
    return run


def test_evaluating_a_run_folder_answers_its_regression_and_writes_every_report(short_run, tmp_path):
    """A run folder is evaluated from its last checkpoint (the regression: a checkpoint carries no retrieval
    data), and the trainer has learned: the regression's position is below the mean pose's on new frames
    (0.80x when written; 8 epochs are short for this head, hence the loose bound), every report written."""
    out = tmp_path / "eval"
    result = run_command("evaluate", [short_run, "--out", out, *SHORT_DATA])
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_frames"] == 40 and summary["answer"] == "regression"
    assert summary["median_position_m"] < 0.9 * summary["mean_pose_baseline"]["median_position_m"]
    for name in ("errors.csv", "trajectory.png", "error_cdf.png"):
        assert (out / name).is_file()
    assert len((out / "errors.csv").read_text().splitlines()) == 41  # a header and a row per frame
    assert np.isfinite(summary["mean_position_m"]) and np.isfinite(summary["mean_orientation_deg"])


def test_the_default_export_of_a_short_run_answers_orientation_within_30_deg(short_run, tmp_path):
    """The default head's regression has not learned orientation after 8 epochs on 216 frames (about 70 deg
    here, bench/RESULTS.md "The trainer's defaults"); the file export writes by default answers the
    retrieval-refined pose, whose orientation comes from the neighbours rolled to the query."""
    model_file, out = tmp_path / "model.onnx", tmp_path / "eval"
    assert run_command("export", [short_run, "-o", model_file]).returncode == 0
    result = run_command("evaluate", [model_file, "--out", out, *SHORT_DATA])
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    print(result.stdout)
    assert summary["answer"] == "refined" and summary["median_orientation_deg"] < 30.0
    assert summary["median_position_m"] < 0.7 * summary["mean_pose_baseline"]["median_position_m"]
    print("the regression alone:", summary["variants"]["regression"])  # 70 deg when written: not yet under 30


def test_train_fraction_keeps_evenly_spaced_frames():
    from eposenet_core.commands.train import build_parser, load_splits

    args = build_parser().parse_args([*TINY_ARGS, "--out", "unused", "--train-fraction", "0.25"])
    splits = load_splits(args)
    assert len(splits.train) == 7 and len(splits.val) == 4  # a quarter of 28; the last loop held out
    full = load_splits(build_parser().parse_args([*TINY_ARGS, "--out", "unused"]))
    assert np.allclose(splits.train.positions[0], full.train.positions[0])
    assert np.allclose(splits.train.positions[-1], full.train.positions[-1])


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


def test_plateau_patience_stops_once_validation_stops_improving(tmp_path):
    """At a learning rate too small to move the weights, the validation error is flat from epoch 1:
    patience 1 stops after epoch 2 of 4; the same run without patience trains all 4."""
    # 48 frames: with fewer, the BatchNorm statistics (which move at any learning rate) still improve epoch 2
    flat = [*TINY_ARGS, "--train-frames", "48", "--epochs", "4", "--lr", "1e-12"]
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
    flat = [*TINY_ARGS, "--lr", "1e-12", "--validate-every", "2"]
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
    result = train([*TINY_ARGS, "--epochs", "2", "--ema", "0.5", "--out", str(run)])
    assert result.returncode == 0, result.stderr
    payload = load_checkpoint(run / "last.ckpt")
    assert payload["ema_steps"] == 2 * 7  # 28 training frames in batches of 4, per epoch
    assert max_difference(payload["model"], payload["training_model"]) > 1e-4
    splits = load_splits(run_options(payload))

    def val_median(model):
        prediction = predict_dataset(model, splits.val)
        return PoseErrors.between(prediction.position, prediction.quaternion, splits.val.positions,
                                  splits.val.quaternions).summary()["median_position_m"]

    logged = json.loads((run / "log.json").read_text())[-1]["val_median_position_m"]
    saved = load_torch_model(run / "last.ckpt")
    assert val_median(saved) == pytest.approx(logged, abs=1e-6)
    raw = tmp_path / "raw.ckpt"  # the same run's raw weights validate differently: the check can fail
    save_checkpoint(raw, {**payload, "model": payload["training_model"]})
    raw_model = load_torch_model(raw)
    assert abs(val_median(raw_model) - logged) > 1e-4
    model_file = tmp_path / "model.onnx"
    export = run_command("export", [run / "last.ckpt", "-o", model_file, "--no-retrieval"])  # the weights alone
    assert export.returncode == 0, export.stderr
    x = np.random.default_rng(0).random((2, 3, 17, 17), dtype=np.float32)
    exported = load_pose_model(model_file).predict(x).position
    assert np.abs(exported - saved.predict(x).position).max() < 1e-4
    assert np.abs(exported - raw_model.predict(x).position).max() > 1e-4
