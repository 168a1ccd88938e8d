"""Checkpoints of earlier versions load through the one migration, in the current schema."""
import math

import pytest
import torch

from eposenet_core.runtime.checkpoint import CHECKPOINT_KIND, load_checkpoint, save_checkpoint
from eposenet_core.runtime.migration import CHECKPOINT_VERSION, SCORE_KEY, migrate
from eposenet_core.runtime.vocabulary import CheckpointError
from eposenet_core.training.schedule import learning_rate_factor
from eposenet_core.training.selection import SCORE_KEY as SELECTION_SCORE_KEY


def version_1_payload():
    """What a run saved before the head, kernels, val_split and val_fraction options and before the score looked
    like, with torch's CosineAnnealingLR state."""
    optimizer = torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], lr=1e-3)
    cosine = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=4)
    for _ in range(3):
        optimizer.step()
        cosine.step()
    return {"kind": CHECKPOINT_KIND, "version": 1, "epoch": 3,
            "model_config": {"group_order": 8, "width": 0.125, "mlp_dims": [16, 16]},
            "args": {"epochs": 4, "lr": 1e-3, "val_data": None},
            "log": [{"epoch": 3, "val_median_position_m": 0.5}], "best": 0.5,
            "scheduler": cosine.state_dict()}


def test_a_version_1_payload_gets_what_its_run_did():
    payload = migrate(version_1_payload())
    assert payload["version"] == CHECKPOINT_VERSION == 6
    assert {k: payload["model_config"][k] for k in ("head", "backbone", "kernels", "uncertainty")} == {
        "head": "mlp", "backbone": "escnn", "kernels": "resnet", "uncertainty": False}
    assert payload["args"]["head"] == "mlp" and payload["args"]["val_split"] == "tail"
    assert payload["uncertainty_calibration"] is None and payload["args"]["calibration"] == "ml"
    # validated on the test split and unscored: no row may choose best.ckpt, and the trainer is told why
    assert payload["best"] == math.inf and all(SCORE_KEY not in row for row in payload["log"])
    assert any("test split" in note for note in payload["migrated"])


def test_the_old_cosine_state_loads_into_the_closed_form_schedule_at_its_epoch():
    payload = migrate(version_1_payload())
    optimizer = torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], lr=1e-3)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda e: learning_rate_factor(e, 4, "cosine", 0))
    scheduler.load_state_dict(payload["scheduler"])
    assert scheduler.last_epoch == 3
    scheduler.step()
    assert optimizer.param_groups[0]["lr"] == pytest.approx(1e-3 * learning_rate_factor(4, 4, "cosine", 0))


def test_a_run_that_held_out_frames_keeps_its_best():
    old = version_1_payload()
    old["args"]["val_fraction"] = 0.1
    old["log"][0][SCORE_KEY] = 0.9
    payload = migrate(old)
    assert payload["best"] == 0.5 and payload["log"][0][SCORE_KEY] == 0.9 and payload["migrated"] == []


def test_a_version_1_run_trained_with_val_data_keeps_its_best():
    """--val-data was validated on its own recording, never the test split: a version-1 run without
    val_fraction that had it keeps its scored rows and best.ckpt (the check fails for the same run without it,
    test_a_version_1_payload_gets_what_its_run_did)."""
    old = version_1_payload()
    old["args"]["val_data"] = "/data/val_recording"
    old["log"][0][SCORE_KEY] = 0.9
    payload = migrate(old)
    assert payload["best"] == 0.5 and payload["log"][0][SCORE_KEY] == 0.9
    assert not any("test split" in note for note in payload["migrated"])


def test_a_version_2_run_keeps_calibrating_by_maximum_likelihood():
    """Version 2 knew one calibration; a resumed run must not switch to today's conformal default."""
    payload = migrate({"version": 2, "args": {"uncertainty": True}, "uncertainty_calibration": {
        "position": 0.4, "orientation": 0.2}})
    assert payload["args"]["calibration"] == "ml" and payload["uncertainty_calibration"]["method"] == "ml"
    assert payload["migrated"] == []
    current = migrate({"version": 3, "args": {"calibration": "conformal"}, "uncertainty_calibration": None})
    assert current["args"]["calibration"] == "conformal"


def test_a_version_3_run_had_no_phase_jitter_and_keeps_training_without_it():
    """Today's default jitters the equivariant head's phase; a run made before must not start to on resume."""
    payload = migrate({"version": 3, "args": {"head": "equivariant"}, "uncertainty_calibration": None})
    assert payload["args"]["phase_jitter"] == 0.0
    current = migrate({"version": 4, "args": {"head": "equivariant", "phase_jitter": 22.5},
                       "uncertainty_calibration": None})
    assert current["args"]["phase_jitter"] == 22.5


def test_a_version_4_run_had_no_calibration_split_and_reopens_its_data_as_it_trained():
    """Today's default holds calibration frames out of the training frames; reopening an older run's data
    that way would take frames it trained on for calibration."""
    payload = migrate({"version": 4, "args": {"head": "equivariant"}, "uncertainty_calibration": None})
    assert payload["args"]["calibration_frames"] == 0
    current = migrate({"version": 5, "args": {"calibration_frames": None}, "uncertainty_calibration": None})
    assert current["args"]["calibration_frames"] is None


def test_a_version_5_run_had_no_light_jitter_and_resumes_without_it():
    payload = migrate({"version": 5, "args": {"head": "equivariant"}, "uncertainty_calibration": None})
    assert payload["args"]["light_jitter"] == 0.0
    current = migrate({"version": 6, "args": {"light_jitter": 0.5}, "uncertainty_calibration": None})
    assert current["args"]["light_jitter"] == 0.5


def test_files_of_every_version_load_and_a_newer_one_is_refused(tmp_path):
    torch.save(version_1_payload(), tmp_path / "v1.ckpt")
    assert load_checkpoint(tmp_path / "v1.ckpt")["args"]["val_split"] == "tail"
    save_checkpoint(tmp_path / "v6.ckpt", {"model_config": {}, "epoch": 1})
    assert load_checkpoint(tmp_path / "v6.ckpt")["version"] == CHECKPOINT_VERSION
    torch.save({**version_1_payload(), "version": 7}, tmp_path / "v7.ckpt")
    with pytest.raises(CheckpointError, match=r"v7.ckpt: checkpoint version 7 is not supported"):
        load_checkpoint(tmp_path / "v7.ckpt")
    broken = version_1_payload()
    del broken["model_config"]
    torch.save(broken, tmp_path / "broken.ckpt")
    with pytest.raises(CheckpointError, match="malformed version-1 checkpoint"):
        load_checkpoint(tmp_path / "broken.ckpt")


def test_the_migration_names_the_selection_score():
    assert SCORE_KEY == SELECTION_SCORE_KEY
