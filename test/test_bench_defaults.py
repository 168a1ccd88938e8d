"""A benchmark compares a recipe with the default's saved errors only where they were trained with today's
defaults: a default changed since (as --light-jitter's did) leaves no comparison rather than a wrong one."""
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))

import camera_worlds  # noqa: E402
from common import learning_options  # noqa: E402

SETTINGS = ("--image-size", "128", "--crop-size", "97")


def test_learning_options_name_what_is_learned_not_where_it_runs():
    options = learning_options(SETTINGS)
    assert options["light_jitter"] == 0.5 and options["image_size"] == 128
    assert learning_options((*SETTINGS, "--num-threads", "1", "--workers", "0")) == options
    assert learning_options((*SETTINGS, "--light-jitter", "0")) != options
    assert json.loads(json.dumps(options)) == options


def test_saved_default_errors_are_refused_when_trained_with_other_defaults(tmp_path, monkeypatch):
    monkeypatch.setattr(camera_worlds, "RESULTS_JSON", tmp_path)
    frames = {"same": {"refined": [[[0.1, 0.2]], [[1.0, 2.0]]], "regression": [[[0.3, 0.4]], [[3.0, 4.0]]]}}
    today = learning_options(SETTINGS)
    section = {"frames": frames, "trainer": today, "database": camera_worlds.DATABASE}
    (tmp_path / "camera_world_w.json").write_text(json.dumps(section))
    saved = camera_worlds.saved_default("w", 1, today)
    assert saved["same"]["regression"][0].tolist() == [[0.3, 0.4]]
    assert camera_worlds.saved_default("w", 2, today) is None  # other seeds
    assert camera_worlds.saved_default("w", 1, learning_options((*SETTINGS, "--light-jitter", "0"))) is None
    (tmp_path / "camera_world_w.json").write_text(json.dumps({"frames": frames}))  # saved before it said
    assert camera_worlds.saved_default("w", 1, today) is None
    # measured while the held-out frames joined the retrieval database: another database, no comparison
    (tmp_path / "camera_world_w.json").write_text(json.dumps({"frames": frames, "trainer": today}))
    assert camera_worlds.saved_default("w", 1, today) is None


def test_a_finished_run_trained_otherwise_is_kept_aside_not_deleted(tmp_path, monkeypatch):
    import common

    run = tmp_path / "n8_eq_default_s0"
    run.mkdir()
    (run / "timing.json").write_text("{}")
    (run / "last.ckpt").write_text("the old run")
    trained = []

    def fake_trainer(cmd, check):  # stands in for eposenet-train: writes what train() reads back
        out = Path(cmd[cmd.index("--out") + 1])
        out.mkdir()
        (out / "log.json").write_text(json.dumps([{"images_per_s": 5.0}]))
        trained.append(out)

    monkeypatch.setattr(common, "same_config", lambda run, options: False)
    monkeypatch.setattr(common.subprocess, "run", fake_trainer)
    monkeypatch.setattr(common, "_progress", lambda run: {"epochs": 1, "train_s": 1.0})
    common.train(run, SETTINGS)
    assert trained == [run] and (tmp_path / "n8_eq_default_s0.replaced" / "last.ckpt").read_text() == "the old run"
    (run / "timing.json").unlink()  # an unfinished run is removed, and the kept one stays
    common.train(run, SETTINGS)
    assert (tmp_path / "n8_eq_default_s0.replaced" / "last.ckpt").exists() and len(trained) == 2


def test_test_recordings_of_another_length_are_rendered_apart_not_reused(tmp_path, monkeypatch):
    rendered = []
    monkeypatch.setattr(camera_worlds, "synth", lambda argv: rendered.append(argv[0]) or 0)
    (tmp_path / "mapping").mkdir()
    (tmp_path / "mapping" / "TrainSplit.txt").write_text("")
    (tmp_path / "same").mkdir()
    (tmp_path / "same" / "TestSplit.txt").write_text("")  # the default's 120-frame recording, already there
    folders = camera_worlds.render("room", tmp_path, 320, 300, camera_worlds.TEST_FRAMES, ("same",))
    assert folders["same"] == tmp_path / "same" and rendered == []
    folders = camera_worlds.render("room", tmp_path, 320, 300, 360, ("same", "evening"))
    assert rendered == [str(tmp_path / "same_t360"), str(tmp_path / "evening_t360")]
    assert set(folders) == {"mapping", "same", "evening"} and folders["evening"] == tmp_path / "evening_t360"
    assert camera_worlds.test_tag(360) == "_t360" and camera_worlds.test_tag(camera_worlds.TEST_FRAMES) == ""


def test_a_validation_route_recipe_renders_the_route_and_trains_on_it(tmp_path, monkeypatch):
    rendered = []
    monkeypatch.setattr(camera_worlds, "synth", lambda argv: rendered.append(argv) or 0)
    (tmp_path / "mapping").mkdir()
    (tmp_path / "mapping" / "TrainSplit.txt").write_text("")
    (tmp_path / "same").mkdir()
    (tmp_path / "same" / "TestSplit.txt").write_text("")
    folders = camera_worlds.render("room", tmp_path, 320, 300, camera_worlds.TEST_FRAMES, ("same",))
    assert "validation" not in folders and rendered == []  # only a recipe that validates on it renders it
    folders = camera_worlds.render("room", tmp_path, 320, 300, camera_worlds.TEST_FRAMES, ("same",), validation=True)
    assert folders["validation"] == tmp_path / "validation" and len(rendered) == 1
    argv = rendered[0]
    assert argv[0] == str(tmp_path / "validation") and argv[argv.index("--splits") + 1] == "validation"
    options = camera_worlds.recipe_options("uncertainty-val-route", tmp_path)
    assert options[options.index("--val-data") + 1] == str(tmp_path / "validation")
    assert camera_worlds.recipe_options("uncertainty", tmp_path) == ("--uncertainty",)
