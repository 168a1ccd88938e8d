"""The camera-like worlds: the renderer's camera agrees with the project's pose convention (with distortion),
depth agrees with geometry, each condition changes what it names and nothing else, recordings are
deterministic by seed, and what eposenet-synth writes is read back by the trainer's datasets."""
from dataclasses import replace

import cv2
import numpy as np
import pytest

from eposenet_core import geometry
from eposenet_core.data.camera_world import textures
from eposenet_core.data.camera_world.camera import AutoExposure, CameraModel
from eposenet_core.data.camera_world.recording import SPLITS, RecordingSpec, record, recording_poses
from eposenet_core.data.camera_world.renderer import WorldRenderer
from eposenet_core.data.camera_world.scene import Box, Light, Stage, Surface
from eposenet_core.data.camera_world.worlds import CONDITIONS, world_of
from eposenet_core.data.synthetic_scene import camera_rotation

DARK = Surface(np.full((8, 8, 3), 40, np.uint8), None, 0.9)
GLOW = Surface(np.full((8, 8, 3), 255, np.uint8), None, 0.9, emissive=1.0)
ROOM = ((0.0, 0.0, 0.0), (3.2, 3.0, 2.5))
EYE = np.array([1.0, 1.5, 1.2])
LOOK_X = camera_rotation(0.0, 0.0, 0.0)  # looking along +x, upright


def shell_stage(extra=()) -> Stage:
    from eposenet_core.data.camera_world.worlds import shell

    boxes = shell(ROOM[0], ROOM[1], [DARK] * 4, DARK, DARK) + list(extra)
    return Stage(tuple(boxes), (Light("point", (1.6, 1.5, 2.0), intensity=3.0),))


def marker_at(point, half=0.012) -> Box:
    """A small glowing square whose face towards the camera (-x) is centred on ``point``."""
    x, y, z = point
    return Box((x, y - half, z - half), (x + 0.005, y + half, z + half), (GLOW,))


def bright_centroid(linear: np.ndarray) -> np.ndarray:
    grey = linear.mean(axis=2)
    mask = grey > 0.5 * grey.max()
    v, u = np.nonzero(mask)
    w = grey[mask]
    return np.array([np.sum((u + 0.5) * w) / w.sum(), np.sum((v + 0.5) * w) / w.sum()])


@pytest.mark.parametrize("distortion", [(0.0, 0.0, 0.0, 0.0, 0.0), (-0.25, 0.06, 0.001, -0.001, 0.0)])
def test_a_rendered_point_projects_where_pose_and_intrinsics_say(distortion):
    camera = CameraModel(distortion=distortion).scaled(240)
    # off the principal point, where distortion moves a point by several pixels; upper left and lower right
    points = [np.array([3.1, 1.5 - 0.9, 1.2 - 0.55]), np.array([3.1, 1.5 + 0.7, 1.2 + 0.5])]
    for point in points:
        with WorldRenderer(shell_stage([marker_at(point)]), camera, shadows=False) as renderer:
            frame = renderer.render(EYE[None], LOOK_X[None], np.zeros(1))
        found = bright_centroid(frame.linear)
        expected = camera.project(point[None], EYE, LOOK_X)[0]
        assert np.linalg.norm(found - expected) < 1.0, (found, expected)
        if any(distortion):  # the check can fail: the same point without the distortion lands elsewhere
            pinhole = replace(camera, distortion=(0.0,) * 5).project(point[None], EYE, LOOK_X)[0]
            assert np.linalg.norm(found - pinhole) > 3.0


def test_depth_is_the_distance_along_the_optical_axis():
    camera = CameraModel().scaled(160)
    with WorldRenderer(shell_stage(), camera, shadows=False) as renderer:
        frame = renderer.render(EYE[None], LOOK_X[None], np.zeros(1))
    # the far wall x = 3.2 is fronto-parallel: every pixel that sees it lies 2.2 m along the axis
    centre = frame.depth[40:80, 50:110]
    assert np.allclose(centre, 3.2 - EYE[0], atol=0.01)
    # a camera tilted 45 deg down sees the floor at its height / sin(45 deg) along the axis, and nearer above
    down = camera_rotation(0.0, -np.pi / 4, 0.0)
    with WorldRenderer(shell_stage(), camera, shadows=False) as renderer:
        floor = renderer.render(EYE[None], down[None], np.zeros(1)).depth
    assert abs(float(floor[59:61, 79:81].mean()) - EYE[2] / np.sin(np.pi / 4)) < 0.01
    assert floor[100, 80] < floor[60, 80] < floor[20, 80]


def changed_parts(a: Stage, b: Stage) -> set:
    """Which parts of a stage differ: lights, fixed boxes, furniture, walkers, camera roll."""
    parts = set()
    if a.lights != b.lights:
        parts.add("lights")
    fixed = [(x.lo, x.hi) for x in a.boxes if not x.movable], [(x.lo, x.hi) for x in b.boxes if not x.movable]
    if fixed[0] != fixed[1]:
        parts.add("boxes")
    moving = [(x.lo, x.hi) for x in a.boxes if x.movable], [(x.lo, x.hi) for x in b.boxes if x.movable]
    if moving[0] != moving[1]:
        parts.add("furniture")
    if a.walkers != b.walkers:
        parts.add("walkers")
    if a.free_roll != b.free_roll:
        parts.add("roll")
    return parts


NAMED = {"same": set(), "evening": {"lights"}, "lights_off": {"lights"}, "moved": {"furniture"},
         "people": {"walkers"}, "handheld": {"roll"}}


@pytest.mark.parametrize("world", ["room", "corridor"])
def test_each_condition_changes_what_it_names_and_nothing_else(world):
    w = world_of(world)
    same = w.stage("same")
    assert set(NAMED) == set(CONDITIONS)
    for condition, parts in NAMED.items():
        assert changed_parts(same, w.stage(condition)) == parts, condition
    positions, quaternions = recording_poses(RecordingSpec(world, "test", "same", rate_hz=2.0))
    for condition in CONDITIONS:
        p, q = recording_poses(RecordingSpec(world, "test", condition, rate_hz=2.0))
        assert np.array_equal(p, positions)
        if condition == "handheld":  # same path and gaze, other roll: the optical axis is unchanged
            axis = geometry.quaternion_to_matrix(q)[:, :, 2]
            assert np.allclose(axis, geometry.quaternion_to_matrix(quaternions)[:, :, 2], atol=1e-9)
            assert geometry.orientation_error_deg(q, quaternions).max() > 90
        else:
            assert np.array_equal(q, quaternions), condition


def test_conditions_change_the_pixels_and_keep_the_poses():
    images, poses = {}, {}
    for condition in ("same", "evening", "lights_off", "moved", "people"):
        spec = RecordingSpec("room", "test", condition, rate_hz=1.0, width=48, shadows=False, motion_blur=False)
        frames = list(record(spec, limit=16))
        images[condition] = np.stack([f.image for f in frames]).astype(float)
        poses[condition] = np.stack([f.position for f in frames])
    for condition in ("evening", "lights_off", "moved", "people"):
        assert np.array_equal(poses[condition], poses["same"])
        per_frame = np.abs(images[condition] - images["same"]).mean(axis=(1, 2, 3))
        assert per_frame.max() > 2.0, condition  # some frame shows it (noise alone differs by about 1 level)


def test_recordings_are_deterministic_by_seed():
    spec = RecordingSpec("apartment", "mapping", rate_hz=2.0, width=48, shadows=False)
    a = [f.image for f in record(spec, limit=3)]
    b = [f.image for f in record(spec, limit=3)]
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    other = [f.image for f in record(replace(spec, seed=1), limit=3)]
    assert not all(np.array_equal(x, y) for x, y in zip(a, other))


def test_auto_exposure_lags_a_change_of_light():
    camera = CameraModel()
    auto = AutoExposure(camera)
    bright, dark = np.full((4, 4, 3), 0.18, np.float32), np.full((4, 4, 3), 0.018, np.float32)
    auto.measure(bright)
    assert auto.exposure().factor(camera) == pytest.approx(1.0, rel=1e-4)
    factors = []
    for _ in range(60):
        auto.measure(dark)
        factors.append(auto.exposure().factor(camera))
    assert factors[0] < 1.5  # one frame after the light dropped tenfold the camera has barely reacted
    assert factors[-1] == pytest.approx(10.0, rel=0.05)  # two seconds later it has caught up
    # shutter first, to its longest (4 ms -> 16 ms), then gain for the rest
    assert auto.exposure().shutter_s == pytest.approx(0.016) and auto.exposure().gain == pytest.approx(2.5, rel=0.05)


def test_procedural_noise_falls_off_like_a_photograph():
    field = textures.fractal_noise(np.random.default_rng(0), 256, slope=-3.0)
    power = np.abs(np.fft.fft2(field)) ** 2
    f = np.hypot(*np.meshgrid(np.fft.fftfreq(256), np.fft.fftfreq(256)))
    keep = (f > 0.02) & (f < 0.3)
    slope = np.polyfit(np.log(f[keep]), np.log(power[keep]), 1)[0]
    assert slope == pytest.approx(-3.0, abs=0.15)


def test_unknown_world_condition_and_split_are_refused():
    with pytest.raises(ValueError, match="unknown world"):
        RecordingSpec("garage")
    with pytest.raises(ValueError, match="unknown condition"):
        RecordingSpec("room", "test", "fog")
    with pytest.raises(ValueError, match="mapping recording"):
        RecordingSpec("room", "mapping", "evening")
    with pytest.raises(ValueError, match="validation recording"):
        RecordingSpec("room", "validation", "people")
    with pytest.raises(ValueError, match="split must be"):
        RecordingSpec("room", "calibration")
    # the sensor noise is seeded by the split's index: the first two keep theirs, so no recording changed
    assert SPLITS[:2] == ("mapping", "test")
    with pytest.raises(ValueError, match="frame rate"):
        RecordingSpec("room", rate_hz=100.0)


def test_a_world_without_a_validation_route_refuses_to_record_one(monkeypatch):
    from eposenet_core.data.camera_world import recording

    bare = replace(world_of("room"), validation=())
    monkeypatch.setattr(recording, "world_of", lambda name, seed=0: bare)
    with pytest.raises(ValueError, match="has no validation route"):
        RecordingSpec("room", "validation")
    assert RecordingSpec("room", "test").split == "test"  # its other routes still record


WORLD_ARGS = ["--world", "room", "--rate", "1", "--width", "64", "--max-frames", "5", "--quiet", "--no-shadows"]


def test_a_world_bag_is_read_back_by_the_trainer(tmp_path):
    from eposenet_core.commands.synth import cli
    from eposenet_core.data.bags import read_messages
    from eposenet_core.data.datasets.bag import BagDataset

    out = tmp_path / "bags"
    assert cli([str(out), "--format", "mcap", "--condition", "evening", *WORLD_ARGS]) == 0
    positions, _ = recording_poses(RecordingSpec("room", "test", "evening", rate_hz=1.0))
    dataset = BagDataset(out / "test")
    assert len(dataset) == 5
    assert np.allclose(dataset.positions, positions[:5], atol=1e-6)
    info = next(read_messages(out / "test", ["/camera/camera_info"])).message
    assert info.width == 64 and info.height == 48 and info.d[0] == pytest.approx(-0.10)
    compressed = tmp_path / "jpeg"
    assert cli([str(compressed), "--format", "mcap", "--compressed", "--splits", "test", *WORLD_ARGS]) == 0
    jpeg_set = BagDataset(compressed / "test")
    assert len(jpeg_set) == 5 and next(jpeg_set.iter_images()).shape == (48, 64, 3)


def test_a_world_7scenes_folder_has_depth_and_camera_info(tmp_path):
    import yaml

    from eposenet_core.commands.synth import cli
    from eposenet_core.data.datasets.seven_scenes import SevenScenesDataset

    out = tmp_path / "scene"
    assert cli([str(out), "--format", "7scenes", *WORLD_ARGS]) == 0
    train, test = SevenScenesDataset(out, "train"), SevenScenesDataset(out, "test")
    assert len(train) == 5 and len(test) == 5
    depth = cv2.imread(str(out / "seq-01" / "frame-000000.depth.png"), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and depth.shape == (48, 64)
    seen = depth[depth != 65535]
    assert seen.size > 0.9 * depth.size and 100 < np.median(seen) < 5000  # millimetres inside a 3 m room
    calibration = yaml.safe_load((out / "camera_info.yaml").read_text())
    assert calibration["image_width"] == 64 and calibration["distortion_model"] == "plumb_bob"


def test_a_validation_route_is_a_training_split_of_its_own_for_val_data(tmp_path, capsys):
    from eposenet_core.commands.synth import cli
    from eposenet_core.data.datasets.seven_scenes import SevenScenesDataset

    out = tmp_path / "validation"
    assert cli([str(out), "--format", "7scenes", *WORLD_ARGS, "--splits", "validation"]) == 0
    validation = SevenScenesDataset(out, "train")  # what --val-data reads
    positions, _ = recording_poses(RecordingSpec("room", "validation", rate_hz=1.0))
    assert len(validation) == 5 and np.allclose(validation.positions, positions[:5], atol=1e-6)
    for other in ("mapping", "test"):  # the check can fail: the other routes walk elsewhere
        others, _ = recording_poses(RecordingSpec("room", other, rate_hz=1.0))
        assert not np.allclose(validation.positions, others[:5], atol=0.05)
    assert cli([str(tmp_path / "both"), "--format", "7scenes", *WORLD_ARGS, "--splits", "mapping",
                "validation"]) == 2
    assert "folder of its own" in capsys.readouterr().err


def test_synth_options_of_worlds_need_a_world(tmp_path, capsys):
    from eposenet_core.commands.synth import cli

    assert cli([str(tmp_path / "x"), "--condition", "evening"]) == 2
    assert "need --world" in capsys.readouterr().err
    assert cli([str(tmp_path / "x"), "--world", "room", "--condition", "evening", "--splits", "mapping"]) == 2
    assert "leaves out" in capsys.readouterr().err


def test_the_tone_curve_reaches_every_code_in_order_and_noise_grows_with_gain():
    from eposenet_core.data.camera_world.camera import _TONE_TABLE, Exposure, develop

    assert np.all(np.diff(_TONE_TABLE.astype(int)) >= 0) and len(np.unique(_TONE_TABLE)) == 256
    camera = CameraModel()
    flat = np.full((64, 64, 3), 0.05, np.float32)
    quiet = develop(flat, Exposure(0.016, 1.0), camera, np.random.default_rng(0)).std()
    loud = develop(flat / 8, Exposure(0.016, 8.0), camera, np.random.default_rng(0)).std()
    assert loud > 2 * quiet  # the same level, reached by gain instead of light, is noisier


def test_motion_blur_subframes_are_centred_on_the_frame_time():
    from eposenet_core.data.camera_world.recording import _subframe_times

    route = world_of("room").test[0]
    camera = CameraModel()
    for t in (0.0, 3.0, route.duration_s):
        times = _subframe_times(route, t, 0.016, camera, free_roll=True)
        assert len(times) % 2 == 1 and times[len(times) // 2] == pytest.approx(t)
        assert times[-1] - times[0] == pytest.approx(0.016 if len(times) > 1 else 0.0)
    assert len(_subframe_times(route, 3.0, 0.016, camera, free_roll=True)) > 1  # a rolling hand blurs
