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
    (tmp_path / "camera_world_w.json").write_text(json.dumps({"frames": frames, "trainer": today}))
    saved = camera_worlds.saved_default("w", 1, today)
    assert saved["same"]["regression"][0].tolist() == [[0.3, 0.4]]
    assert camera_worlds.saved_default("w", 2, today) is None  # other seeds
    assert camera_worlds.saved_default("w", 1, learning_options((*SETTINGS, "--light-jitter", "0"))) is None
    (tmp_path / "camera_world_w.json").write_text(json.dumps({"frames": frames}))  # saved before it said
    assert camera_worlds.saved_default("w", 1, today) is None
