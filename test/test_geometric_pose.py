"""The geometric pose: PnP recovers a known pose (and fails with the wrong lens), a map's points land where
their keypoints were seen, a new frame of a rendered world is localized to centimetres, the map file
round-trips and refuses malformed input in one line, and export --map, the estimator and eval use it."""
import json
from dataclasses import replace

import numpy as np
import pytest
from cli_harness import run_command

from eposenet_core import geometry
from eposenet_core.data.camera_calibration import dataset_intrinsics
from eposenet_core.data.camera_world.camera import CameraModel
from eposenet_core.data.camera_world.recording import RecordingSpec, frame_times
from eposenet_core.data.datasets.base import SubsetDataset
from eposenet_core.data.datasets.seven_scenes import SevenScenesDataset
from eposenet_core.data.synthetic_scene import camera_rotation
from eposenet_core.evaluation.geometric_inference import PRIOR_LIMIT_FLOOR
from eposenet_core.evaluation.map_building import build_map, pose_distances
from eposenet_core.runtime.geometric_pose import (GEOMETRIC, GeometricRefiner, GeometricSettings,
                                                  candidate_keyframes, capped_sigma, solve_pnp)
from eposenet_core.runtime.intrinsics import CameraIntrinsics
from eposenet_core.runtime.local_features import CONTRAST, OPENCV_CONTRAST, detect, match
from eposenet_core.runtime.localization_map import MAP_FORMAT, LocalizationMap, MapError, map_path_for

CAMERA = CameraIntrinsics(640, 480, 585.0, 585.0, 319.5, 239.5, (-0.10, 0.03, 0.0, 0.0, 0.0))
MAPPING_FRAMES, TEST_FRAMES = 24, 4


def seen_points(rng, position, rotation, count=300):
    """Points 1.5-4 m in front of a camera pose, and their distorted pixels (OpenCV convention)."""
    import cv2

    rays = np.column_stack([rng.uniform(-0.5, 0.5, count), rng.uniform(-0.38, 0.38, count), np.ones(count)])
    camera = rays * rng.uniform(1.5, 4.0, (count, 1))
    world = camera @ rotation.T + position
    pixels, _ = cv2.projectPoints(camera, np.zeros(3), np.zeros(3), CAMERA.matrix(), CAMERA.coefficients())
    pixels = pixels.reshape(-1, 2)
    inside = (pixels[:, 0] >= 0) & (pixels[:, 0] < 640) & (pixels[:, 1] >= 0) & (pixels[:, 1] < 480)
    return world[inside], pixels[inside]


@pytest.fixture(scope="module")
def pose():
    return np.array([1.2, 0.7, 1.4]), camera_rotation(0.6, -0.1, 0.2)


def test_pnp_recovers_the_pose_through_outliers_and_its_sigma_grows_with_the_noise(pose):
    rng = np.random.default_rng(0)
    world, pixels = seen_points(rng, *pose)
    sigmas = []
    for noise in (0.3, 3.0):
        observed = pixels + rng.normal(0.0, noise, pixels.shape)
        outliers = rng.random(len(observed)) < 0.3
        observed[outliers] = rng.uniform(0, 480, (outliers.sum(), 2))
        position, rotation, mask, sigma = solve_pnp(world, observed, CAMERA, 8.0, 1000)
        assert np.linalg.norm(position - pose[0]) < 0.01 * noise
        assert geometry.orientation_error_deg(geometry.matrix_to_quaternion(rotation),
                                              geometry.matrix_to_quaternion(pose[1])) < 0.2 * noise
        assert mask[~outliers].mean() > 0.95 and mask[outliers].mean() < 0.1
        sigmas.append(np.asarray(sigma))
    assert np.all(sigmas[1] > 5 * sigmas[0])  # ten times the pixel noise: about ten times the sigma


def test_pnp_with_the_lens_distortion_left_out_misses(pose):
    world, pixels = seen_points(np.random.default_rng(1), *pose)
    exact = solve_pnp(world, pixels, CAMERA, 1.0, 1000)
    assert np.linalg.norm(exact[0] - pose[0]) < 1e-4 and exact[2].all()  # noise-free: every point, exactly
    pinhole = solve_pnp(world, pixels, CameraIntrinsics(640, 480, 585.0, 585.0, 319.5, 239.5), 1.0, 1000)
    assert np.linalg.norm(pinhole[0] - pose[0]) > 0.01 and pinhole[2].mean() < 0.8  # the lens left out


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A small rendering of the room world at 320x240: a mapping recording and a few test frames."""
    from eposenet_core.commands.synth import cli

    out = tmp_path_factory.mktemp("world") / "room"
    common = ["--world", "room", "--format", "7scenes", "--width", "320", "--quiet", "--no-motion-blur"]
    for split, frames, folder in (("mapping", MAPPING_FRAMES, "map"), ("test", TEST_FRAMES, "test")):
        rate = frames / len(frame_times(RecordingSpec("room", split, rate_hz=1.0)))
        assert cli([str(out / folder), *common, "--rate", f"{rate:.4f}", "--splits", split]) == 0
    return SevenScenesDataset(out / "map", "train"), SevenScenesDataset(out / "test", "test")


@pytest.fixture(scope="module")
def world_map(world):
    train, _ = world
    return build_map(train, train.positions, train.quaternions, dataset_intrinsics(train), spacing_m=0.3,
                     spacing_deg=30.0)


def test_map_points_project_where_their_keypoints_were_seen(world, world_map):
    train, _ = world
    camera = CameraModel().scaled(320)
    offsets = world_map.feature_offsets
    errors, pinhole = [], []
    for k, frame in enumerate(world_map.keyframe_frames[:4]):
        rows = slice(offsets[k], offsets[k + 1])
        rotation = geometry.quaternion_to_matrix(train.quaternions[frame])
        projected = camera.project(world_map.points[rows], train.positions[frame], rotation) - 0.5  # OpenCV's
        errors.append(np.linalg.norm(projected - world_map.keypoints[rows], axis=1))
        flat = CameraModel(distortion=(0.0,) * 5).scaled(320)
        pinhole.append(np.linalg.norm(flat.project(world_map.points[rows], train.positions[frame], rotation) - 0.5
                                      - world_map.keypoints[rows], axis=1))
    errors, pinhole = np.concatenate(errors), np.concatenate(pinhole)
    assert len(errors) > 200 and np.median(errors) < 0.05 and np.percentile(errors, 95) < 0.5
    assert np.percentile(pinhole, 90) > 2.0  # the same points projected without the lens: the check can fail
    assert np.median(cross_view_depths(train, world_map)) < 0.02  # and at the depth another view sees them


def cross_view_depths(train, lmap):
    """Relative differences between each map point's depth in the next keyframe and the depth the renderer
    drew there (points placed at a wrong depth, in the wrong units or along the wrong ray miss it)."""
    camera = CameraModel().scaled(320)
    errors = []
    for k in range(len(lmap) - 1):
        rows = slice(lmap.feature_offsets[k], lmap.feature_offsets[k + 1])
        other = int(lmap.keyframe_frames[k + 1])
        rotation = geometry.quaternion_to_matrix(train.quaternions[other])
        z = (lmap.points[rows] - train.positions[other]) @ rotation[:, 2]
        uv = camera.project(lmap.points[rows], train.positions[other], rotation)
        inside = np.isfinite(uv).all(1) & (uv[:, 0] >= 0) & (uv[:, 0] < 320) & (uv[:, 1] >= 0) & (uv[:, 1] < 240)
        depth = train.load_depth(other)[uv[inside, 1].astype(int), uv[inside, 0].astype(int)]
        errors.append(np.abs(z[inside] - depth) / z[inside])
    errors = np.concatenate(errors)
    return errors[np.isfinite(errors)]


def test_intrinsics_follow_a_resized_frame_and_refuse_another_aspect_ratio():
    half = CAMERA.for_size(320, 240)
    assert (half.fx, half.cx, half.cy) == (292.5, 159.5, 119.5)  # pixel corners scale: (c + 0.5) / 2 - 0.5
    assert CAMERA.for_size(640, 480) is CAMERA
    with pytest.raises(ValueError, match="aspect ratio"):
        CAMERA.for_size(640, 360)


def oracle_frames(train, test, index):
    return np.argsort(pose_distances(train.positions, train.quaternions, test.positions[index],
                                     test.quaternions[index], 0.15, 15.0))[:20]


def test_a_new_frame_is_localized_to_centimetres(world, world_map):
    train, test = world
    refiner = GeometricRefiner(world_map)
    shifts = []
    for i in range(len(test)):
        answer = refiner.solve(test.load_image(i), oracle_frames(train, test, i))
        if answer.accepted:
            shifts.append(np.linalg.norm(answer.position - test.positions[i]))
            assert answer.inliers >= refiner.settings.min_inliers and np.all(answer.raw_sigma > 0)
    assert len(shifts) >= len(test) // 2 and np.median(shifts) < 0.03


def test_a_map_far_from_the_prior_falls_back(world, world_map):
    train, test = world
    refiner = GeometricRefiner(world_map)
    world_map.metadata["prior_limits"] = [0.5, 10.0]
    try:  # frame 1: frame 0's features since the contrast threshold of 2026-12-24 give a wrong pose (0.6 m off)
        frames = oracle_frames(train, test, 1)
        near = refiner.refine(test.load_image(1), test.positions[1], test.quaternions[1], None, frames)
        far = refiner.refine(test.load_image(1), test.positions[1] + 2.0, test.quaternions[1], None, frames)
    finally:
        world_map.metadata["prior_limits"] = None
    assert near.source == GEOMETRIC and far.source == "disagrees_with_prior"


def test_features_detected_elsewhere_are_the_ones_solved_and_their_errors_fall_back(world, world_map):
    from concurrent.futures import ThreadPoolExecutor

    import cv2

    train, test = world
    refiner = GeometricRefiner(world_map)
    rgb, frames = test.load_image(0), oracle_frames(train, test, 0)
    here = refiner.solve(rgb, frames)
    with ThreadPoolExecutor(1) as pool:
        elsewhere = refiner.solve(rgb, frames, pending=pool.submit(refiner.features, rgb))
        other_frame = refiner.solve(rgb, frames, pending=pool.submit(refiner.features, np.zeros_like(rgb)))

        def broken():
            raise cv2.error("detector failed")

        failed = refiner.refine(rgb, test.positions[0], test.quaternions[0], None, frames, pending=pool.submit(broken))
    assert here.accepted and np.allclose(elsewhere.position, here.position) and elsewhere.matches == here.matches
    assert other_frame.source == "few_matches" and other_frame.matches == 0  # a blank frame's features, not rgb's
    assert failed.source == "geometric_error" and "detector failed" in failed.detail


def opencv_matches(query, reference, ratio=0.8):
    """Mutual ratio-test matches by OpenCV's brute-force matcher run both ways (what match() replaced)."""
    import cv2

    matcher = cv2.BFMatcher(cv2.NORM_L2)
    q, r = query.astype(np.float32), reference.astype(np.float32)
    back = {m.queryIdx: m.trainIdx for m in matcher.match(r, q)}
    return {(m[0].queryIdx, m[0].trainIdx) for m in matcher.knnMatch(q, r, k=2)
            if m[0].distance < ratio * m[1].distance and back[m[0].trainIdx] == m[0].queryIdx}


def test_matches_are_the_mutual_ratio_test_pairs(world, world_map):
    train, test = world
    keyframe = candidate_keyframes(world_map, oracle_frames(train, test, 1), 1)[0]  # where test frame 1 was taken
    query, reference = detect(test.load_image(1), 2000)[1], world_map.features(int(keyframe))[1]
    pairs = set(zip(*(index.tolist() for index in match(query, reference))))
    assert len(pairs) > 20 and pairs == opencv_matches(query, reference)
    assert pairs != opencv_matches(query, reference, ratio=0.9)  # the check sees the ratio
    assert all(len(m) == 0 for m in (*match(query[:0], reference), *match(query, reference[:1])))


def test_frames_are_detected_with_the_contrast_threshold_their_map_records(world, world_map):
    train, _ = world
    assert world_map.contrast == CONTRAST
    low = np.rint(0.25 * train.load_image(0).astype(np.float32) + 96).astype(np.uint8)  # a low-contrast frame
    found, found_before = len(detect(low, 2000)[0]), len(detect(low, 2000, OPENCV_CONTRAST)[0])
    assert found > 1.5 * found_before  # the lower threshold finds what OpenCV's default misses
    older = replace(world_map, metadata={k: v for k, v in world_map.metadata.items() if k != "contrast"})
    assert older.contrast == OPENCV_CONTRAST  # a map that records none was detected with OpenCV's default
    assert len(GeometricRefiner(older).features(low)[0]) == found_before
    assert len(GeometricRefiner(world_map).features(low)[0]) == found
    with pytest.raises(MapError, match="contrast threshold"):
        replace(world_map, metadata={**world_map.metadata, "contrast": -1.0})


def test_candidates_take_the_retrievals_and_the_thumbnails_keyframes_in_turn(world_map):
    frames = np.flatnonzero(np.isin(world_map.frame_keyframes, [3, 1]))  # database frames of keyframes 3 and 1
    frames = np.concatenate([frames[world_map.frame_keyframes[frames] == 3], frames[world_map.frame_keyframes[frames]
                                                                                    == 1]])
    assert list(candidate_keyframes(world_map, frames, 5, [1, 7, 2])) == [3, 1, 7, 2]
    assert list(candidate_keyframes(world_map, frames, 1, [1, 7, 2])) == [3, 1, 7, 2]  # 3 alone retrieved
    assert list(candidate_keyframes(world_map, frames, 1)) == [3]


def test_the_thumbnail_lookup_finds_a_keyframe_whatever_the_exposure(world, world_map):
    train, _ = world
    import cv2

    refiner = GeometricRefiner(world_map)
    images = [train.load_image(int(f)) for f in world_map.keyframe_frames]
    plain = np.stack([cv2.resize(i, (16, 12), interpolation=cv2.INTER_AREA).astype(np.float32).ravel() for i in images])
    missed = 0
    for k, rgb in enumerate(images):
        darker = np.rint(0.5 * rgb.astype(np.float32) + 10).astype(np.uint8)  # gain and offset changed
        assert refiner.looked_up(rgb)[0] == k and refiner.looked_up(darker)[0] == k
        assert len(refiner.looked_up(rgb)) == refiner.settings.lookup_candidates
        small = cv2.resize(darker, (16, 12), interpolation=cv2.INTER_AREA).astype(np.float32).ravel()
        missed += int(np.argmin(((plain - small) ** 2).sum(1)) != k)
    assert missed > len(images) // 2  # the same pixels without the mean and the norm: mostly another keyframe
    assert len(GeometricRefiner(world_map, GeometricSettings(lookup_candidates=0)).looked_up(rgb)) == 0
    old = replace(world_map, keyframe_thumbnails=None, metadata={**world_map.metadata, "format": 1})
    assert len(GeometricRefiner(old).looked_up(rgb)) == 0  # a map of format 1 has none to look up
    with pytest.raises(ValueError, match="lookup candidates"):
        GeometricSettings(lookup_candidates=-1)


def test_the_map_file_round_trips_and_refuses_malformed_files(tmp_path, world_map):
    path = map_path_for(tmp_path / "model.onnx")
    assert path.name == "model.map.npz"
    world_map.save(path)
    loaded = LocalizationMap.load(path)
    # uncalibrated, the map needs nothing of format 3: the file says 2, so a node from before the cap reads it
    assert world_map.metadata["format"] == MAP_FORMAT == 3 and world_map.metadata["calibration"] is None
    assert np.array_equal(loaded.descriptors, world_map.descriptors)
    assert loaded.metadata == {**world_map.metadata, "format": 2}
    assert np.array_equal(loaded.keyframe_thumbnails, world_map.keyframe_thumbnails)
    capped = {"position": 2.0, "orientation": 3.0, "inlier_cap": 300.0}
    replace(world_map, metadata={**world_map.metadata, "calibration": capped}).save(path)
    assert LocalizationMap.load(path).metadata["format"] == 3
    # a cap without thumbnails fits no format: refused before the file is touched, not written to be refused
    old = replace(world_map, keyframe_thumbnails=None, metadata={**world_map.metadata, "format": 1})
    old.metadata["calibration"] = capped  # as calibrate_map sets it, in place
    with pytest.raises(MapError, match="thumbnails"):
        old.save(path)
    assert LocalizationMap.load(path).metadata["format"] == 3
    uncapped = {"position": 2.0, "orientation": 3.0}  # format 2, before the cap: still read, without one
    replace(world_map, metadata={**world_map.metadata, "format": 2, "calibration": uncapped}).save(path)
    assert GeometricRefiner(LocalizationMap.load(path)).inlier_cap is None
    replace(world_map, keyframe_thumbnails=None, metadata={**world_map.metadata, "format": 1}).save(path)
    assert LocalizationMap.load(path).keyframe_thumbnails is None  # format 1, before thumbnails: still read
    for broken, expected in (({"keyframe_thumbnails": None}, "holds its keyframes' thumbnails"),
                             ({"keyframe_thumbnails": world_map.keyframe_thumbnails[:-1]}, "keyframe_thumbnails")):
        with pytest.raises(MapError, match=expected):
            replace(world_map, **broken)
    assert loaded.intrinsics == world_map.intrinsics
    (tmp_path / "junk.map.npz").write_bytes(b"not a zip")
    arrays = {name: getattr(world_map, name) for name in ("keyframe_frames", "keyframe_positions",
                                                          "keyframe_quaternions", "frame_keyframes", "frame_positions",
                                                          "keypoints", "points", "descriptors",
                                                          "keyframe_thumbnails")}
    cases = {"junk.map.npz": "not a localization map", "missing.map.npz": "no such map file"}
    np.savez(tmp_path / "offsets.map.npz", metadata=json.dumps(world_map.metadata), **arrays,
             feature_offsets=world_map.feature_offsets[:-1])
    cases["offsets.map.npz"] = "offsets"
    np.savez(tmp_path / "version.map.npz", metadata=json.dumps({**world_map.metadata, "format": 99}), **arrays,
             feature_offsets=world_map.feature_offsets)
    cases["version.map.npz"] = "format 99"
    np.savez(tmp_path / "pickle.map.npz", metadata=np.array([{"code": 1}], dtype=object), **arrays,
             feature_offsets=world_map.feature_offsets)
    cases["pickle.map.npz"] = "not a localization map"
    calibration = {"position": 1.0, "orientation": 1.0, "inlier_cap": 100.0,
                   "covariance": {"variance_ratio": [1.0, -1.0]}}
    np.savez(tmp_path / "covariance.map.npz", metadata=json.dumps({**world_map.metadata, "calibration": calibration}),
             **arrays, feature_offsets=world_map.feature_offsets)
    cases["covariance.map.npz"] = "malformed covariance fit"
    # format 3's factors were fitted on capped sigma: a calibration without its cap (or a bad one) is refused
    for name, cap in (("uncapped.map.npz", None), ("cap.map.npz", -1.0)):
        broken = {key: value for key, value in {**calibration, "inlier_cap": cap}.items()
                  if key != "covariance" and value is not None}
        np.savez(tmp_path / name, metadata=json.dumps({**world_map.metadata, "calibration": broken}), **arrays,
                 feature_offsets=world_map.feature_offsets)
        cases[name] = "inlier cap"
    for name, expected in cases.items():
        with pytest.raises(MapError, match=expected) as caught:
            LocalizationMap.load(tmp_path / name)
        assert "\n" not in str(caught.value)


@pytest.fixture(scope="module")
def exported(world, tmp_path_factory):
    """A one-epoch run on the world's mapping frames, exported as by default: with its map (the data records its
    camera)."""
    train, _ = world
    root = tmp_path_factory.mktemp("geometric")
    result = run_command("train", [str(train.scene), "--out", str(root / "run"), "--epochs", "1", "--image-size",
                                   "36", "--crop-size", "33", "--width", "0.125", "--mlp-dims", "16", "16",
                                   "--batch-size", "4", "--quiet", "--num-threads", "1", "--workers", "0"])
    assert result.returncode == 0, result.stderr
    result = run_command("export", [str(root / "run"), "-o", str(root / "model.onnx")])
    assert result.returncode == 0, result.stderr
    assert "model.map.npz" in result.stdout and "keyframes" in result.stdout
    return root / "model.onnx"


def test_no_map_leaves_the_map_out_and_removes_an_older_one(exported, tmp_path):
    import shutil

    shutil.copy(map_path_for(exported), tmp_path / "model.map.npz")  # an older export's map
    result = run_command("export", [str(exported.parent / "run"), "-o", str(tmp_path / "model.onnx"), "--no-map"])
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "model.onnx").is_file() and not (tmp_path / "model.map.npz").exists()
    assert "keyframes" not in result.stdout and "no localization map" not in result.stdout


def test_only_depth_beside_a_calibration_file_counts_as_registered(world, tmp_path):
    import shutil

    train, _ = world
    assert train.has_depth() and train.depth_registered()  # eposenet-synth writes camera_info.yaml beside
    bare = tmp_path / "room"
    shutil.copytree(train.scene, bare, ignore=shutil.ignore_patterns("camera_info.yaml"))
    microsoft = SevenScenesDataset(bare, "train")  # laid out as Microsoft's 7-Scenes: depth, no calibration file
    assert microsoft.has_depth() and not microsoft.depth_registered()
    assert not WithoutDepth(train, np.arange(3)).depth_registered()
    lmap = build_map(SubsetDataset(microsoft, np.arange(12)), microsoft.positions[:12], microsoft.quaternions[:12],
                     dataset_intrinsics(microsoft), spacing_m=0.3, spacing_deg=30.0)
    assert lmap.metadata["placement"] == "triangulation"


def test_the_estimator_publishes_the_geometric_pose_with_the_map_beside_the_model(world, exported):
    from eposenet_ros.pose_estimator import PoseEstimator

    _, test = world
    estimator = PoseEstimator(exported)
    limits = estimator.refiner.map.metadata["prior_limits"]  # fitted on validation frames that miss themselves
    assert limits[0] > PRIOR_LIMIT_FLOOR[0] and limits[1] > PRIOR_LIMIT_FLOOR[1]
    calibration = estimator.refiner.map.metadata["calibration"]  # the export's: the median inliers of its frames
    assert calibration["inlier_cap"] >= estimator.refiner.settings.min_inliers
    assert estimator.refiner.inlier_cap == calibration["inlier_cap"]
    estimates = [estimator.estimate_rgb(test.load_image(i)) for i in range(len(test))]
    geometric = [i for i, e in enumerate(estimates) if e.source == GEOMETRIC]
    assert geometric, [e.fallback for e in estimates]
    assert max(np.linalg.norm(estimates[i].position - test.positions[i]) for i in geometric) < 0.1
    assert all(e.fallback is not None for e in estimates if e.source != GEOMETRIC)
    without = PoseEstimator(exported, geometric=None)
    assert without.refiner is None and without.estimate_rgb(test.load_image(0)).source == "refined"


def test_model_info_states_the_maps_inlier_cap(exported, capsys):
    from eposenet_core.commands.model_info import main

    cap = LocalizationMap.load(map_path_for(exported)).metadata["calibration"]["inlier_cap"]
    assert main(["--model", str(exported)]) == 0
    assert f"stops shrinking past {cap:g} PnP inliers" in capsys.readouterr().out


def test_a_depth_topic_is_refused_without_a_map_or_a_bag(exported, tmp_path):
    run = exported.parent / "run"
    for extra, expected in ((["--no-map"], "they need a map"),
                            ([], "reads depth images from a bag; this run's data is 7scenes")):
        result = run_command("export", [str(run), "-o", str(tmp_path / "m.onnx"), "--depth-topic", "/d", *extra])
        assert result.returncode == 2 and expected in result.stderr, result.stderr
    assert not (tmp_path / "m.onnx").exists()


def test_a_map_of_another_export_is_refused(tmp_path, world_map, exported):
    import shutil

    from eposenet_ros.pose_estimator import PoseEstimator

    shutil.copy(exported, tmp_path / "model.onnx")
    own = LocalizationMap.load(map_path_for(exported))
    fewer = replace(own, frame_keyframes=own.frame_keyframes[:-3], frame_positions=own.frame_positions[:-3])
    elsewhere = replace(own, frame_positions=own.frame_positions + 0.5)  # as many frames, other ones
    # an older export's map, whose frame table also covered the held-out frames then in the database
    for other in (fewer, elsewhere, world_map):
        other.save(tmp_path / "model.map.npz")
        with pytest.raises(MapError, match="export the model and its map together"):
            PoseEstimator(tmp_path / "model.onnx")
    own.save(tmp_path / "model.map.npz")  # the same frames in the same order: accepted
    assert PoseEstimator(tmp_path / "model.onnx").refiner is not None


def test_eval_scores_the_geometric_pose_as_the_answer(world, exported, tmp_path):
    train, test = world
    result = run_command("evaluate", [str(exported), str(test.scene), "--out", str(tmp_path), "--train-data",
                                      str(train.scene)])
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["answer"] == GEOMETRIC and "geometric (PnP; else refined)" in result.stdout
    assert 0.0 < summary["geometric"]["published_geometric"] <= 1.0
    assert summary["variants"][GEOMETRIC]["median_position_m"] <= summary["variants"]["refined"]["median_position_m"]


def test_the_node_publishes_the_geometric_pose_counts_it_and_takes_camera_info(world, exported):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter import Parameter
    from ros_harness import Graph, image_message, wait_until
    from sensor_msgs.msg import CameraInfo

    from eposenet_ros.localizer import Localizer

    _, test = world
    graph = Graph()
    try:
        node = graph.add(Localizer(context=graph.context, parameter_overrides=[
            Parameter("model_path", value=str(exported)), Parameter("diagnostics_period", value=0.2)]))
        graph.wait_for_subscriber()
        diagnostics = []
        graph.node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
        shifts = []
        for i in range(len(test)):
            pose = graph.send_and_wait(image_message(test.load_image(i), 30_000_000_000 + i))
            p = pose.pose.position
            shifts.append(np.linalg.norm(np.array([p.x, p.y, p.z]) - test.positions[i]))
        assert min(shifts) < 0.05

        def counts():
            values = {v.key: int(v.value) for a in diagnostics[-1:] for v in a.status[0].values
                      if v.key.startswith(("published_geometric", "fallback_"))}
            return values.pop("published_geometric", 0), sum(values.values())
        assert wait_until(lambda: sum(counts()) >= len(test))  # every frame of the first pass counted
        geometric, fallbacks = counts()
        assert geometric >= 1
        info = CameraInfo(width=320, height=240, distortion_model="plumb_bob", d=[0.0] * 5,
                          k=[3 * 292.5, 0.0, 159.5, 0.0, 3 * 292.5, 119.5, 0.0, 0.0, 1.0])
        publisher = graph.node.create_publisher(CameraInfo, "/camera_info", 10)
        assert wait_until(lambda: publisher.publish(info) or node.logic.estimator.intrinsics is not None)
        for i in range(len(test)):  # the wrong focal length: fewer frames localized geometrically (a wall seen
            graph.send_and_wait(image_message(test.load_image(i), 31_000_000_000 + i))  # 3x further may still fit)
        assert wait_until(lambda: sum(counts()) >= geometric + fallbacks + len(test))
        assert counts()[0] - geometric < geometric
    finally:
        graph.close()


class WithoutDepth(SubsetDataset):
    """The same frames, as data without depth (a bag, Cambridge): the map triangulates."""

    def has_depth(self) -> bool:
        return False


def map_depth_errors(train, lmap):
    """Each map point's depth in its keyframe against the depth the renderer drew at its keypoint, relative."""
    errors = []
    for k, frame in enumerate(lmap.keyframe_frames):
        rows = slice(lmap.feature_offsets[k], lmap.feature_offsets[k + 1])
        depth = train.load_depth(int(frame))
        rotation = geometry.quaternion_to_matrix(train.quaternions[frame])
        z = (lmap.points[rows] - train.positions[frame]) @ rotation[:, 2]
        u, v = np.rint(lmap.keypoints[rows]).astype(int).T
        errors.append(np.abs(z - depth[np.clip(v, 0, 239), np.clip(u, 0, 319)]) / z)
    return np.concatenate(errors)


def test_without_depth_the_map_triangulates_points_where_the_renderer_drew_them(world):
    train, _ = world
    frames = WithoutDepth(train, np.arange(len(train)))
    camera = dataset_intrinsics(train)
    lmap = build_map(frames, train.positions, train.quaternions, camera, spacing_m=0.3, spacing_deg=30.0)
    assert lmap.metadata["placement"] == "triangulation" and len(lmap.points) > 300
    assert np.nanmedian(map_depth_errors(train, lmap)) < 0.02
    wrong = replace(camera, fx=1.2 * camera.fx, fy=1.2 * camera.fy)  # the check fails with the wrong lens
    misplaced = build_map(frames, train.positions, train.quaternions, wrong, spacing_m=0.3, spacing_deg=30.0)
    assert np.nanmedian(map_depth_errors(train, misplaced)) > 0.05


def test_a_bags_camera_info_gives_its_intrinsics(tmp_path):
    from eposenet_core.commands.synth import cli
    from eposenet_core.data.datasets.bag import BagDataset

    assert cli([str(tmp_path / "bags"), "--world", "room", "--format", "mcap", "--compressed", "--splits", "test",
                "--rate", "1", "--width", "64", "--max-frames", "2", "--quiet", "--no-shadows"]) == 0
    bag = BagDataset(tmp_path / "bags" / "test")
    assert bag.image_topic.endswith("/compressed")
    assert dataset_intrinsics(bag) == CAMERA.for_size(64, 48)  # CameraModel's, written half a pixel less


def test_a_keyframe_without_usable_features_gives_no_points():
    from eposenet_core.evaluation.map_building import back_projected

    for keypoints in (np.zeros((0, 2), np.float32), np.array([[10.0, 10.0]], np.float32)):
        keep, points = back_projected(keypoints, np.full((48, 64), np.nan, np.float32), CAMERA.for_size(64, 48),
                                      np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
        assert not keep.any() and points.shape == (0, 3)


def test_each_answer_gets_its_own_files_covariance_fit(world_map):
    """answer_fits: a calibrated map's geometric pose has the map's fit, even for a model without uncertainty
    (whose refined pose has no sigma); an uncalibrated map's geometric pose shares the refined pose's fit,
    with whose sigma it goes out; a model with uncertainty but without retrieval answers the regression."""
    from types import SimpleNamespace

    from eposenet_core.runtime.answer_covariance import answer_fits
    from eposenet_core.runtime.disagreement import SigmaWidening
    from eposenet_core.runtime.uncertainty import CovarianceFit

    def fit(ratio):
        return CovarianceFit((ratio, ratio), {"position": (2.5, 2.8, 3.4), "orientation": (2.4, 2.7, 3.3),
                                              "pose": (3.3, 3.6, 4.2)}, 40)

    calibrated = GeometricRefiner(replace(world_map, metadata={**world_map.metadata, "calibration": {
        "position": 1.0, "orientation": 1.0, "inlier_cap": 100.0, "covariance": fit(0.5).to_dict()}}))
    uncalibrated = GeometricRefiner(replace(world_map, metadata={**world_map.metadata, "calibration": None}))
    plain = SimpleNamespace(metadata={}, retrieval=None)
    assert answer_fits(plain, True, calibrated) == {GEOMETRIC: fit(0.5)}
    assert answer_fits(plain, True, uncalibrated) == {}
    retrieval = SimpleNamespace(widening=SigmaWidening(0.0, 0.0, 1.0, 1.0, 40, covariance=fit(2.0)))
    uncertain = SimpleNamespace(metadata={"uncertainty": True, "uncertainty_calibration": {
        "position": 1.0, "orientation": 1.0, "covariance": fit(1.5).to_dict()}}, retrieval=retrieval)
    assert answer_fits(uncertain, True, calibrated) == {"refined": fit(2.0), GEOMETRIC: fit(0.5)}
    assert answer_fits(uncertain, True, uncalibrated) == {"refined": fit(2.0), GEOMETRIC: fit(2.0)}
    assert answer_fits(uncertain, False, None) == {"regression": fit(1.5)}


def test_the_pnp_sigma_stops_shrinking_past_the_inlier_cap():
    raw = np.array([0.002, 0.001])
    assert capped_sigma(raw, 100, 400.0) == pytest.approx(raw)  # below the cap: the fit's own
    assert capped_sigma(raw, 1600, 400.0) == pytest.approx(2.0 * raw)  # 4x the cap: as if on the cap's inliers
    assert capped_sigma(raw, 1600, None) == pytest.approx(raw)  # a map calibrated before the cap


def test_a_frame_with_more_inliers_than_the_cap_gets_the_capped_sigma(world, world_map):
    train, test = world
    cap = 10.0  # below any accepted frame's inliers
    refiner = GeometricRefiner(replace(world_map, metadata={**world_map.metadata, "calibration": {
        "position": 2.0, "orientation": 3.0, "inlier_cap": cap}}))
    answer = next(a for a in (refiner.solve(test.load_image(i), oracle_frames(train, test, i))
                              for i in range(len(test))) if a.accepted)
    assert answer.inliers > cap and refiner.inlier_cap == cap
    assert answer.sigma == pytest.approx(answer.raw_sigma * np.sqrt(answer.inliers / cap) * [2.0, 3.0])


def correlated_frames(rng, inliers: np.ndarray):
    """Error norms [N, 2], PnP sigma [N, 2] and planar errors [N, 2] of frames whose matches share part of their
    error: per axis a 1/sqrt(inliers) part, which the fit's own sigma describes, and a floor that more inliers
    do not average away (3-D isotropic Gaussian errors)."""
    raw = np.stack([0.02 / np.sqrt(inliers), 0.01 / np.sqrt(inliers)], 1)
    scale = np.sqrt(raw ** 2 + np.array([0.0012, 0.0006]) ** 2)
    position, turn = (rng.normal(size=(len(inliers), 3)) * scale[:, k:k + 1] for k in (0, 1))
    norms = np.stack([np.linalg.norm(position, axis=1), np.linalg.norm(turn, axis=1)], 1)
    return norms, raw, np.stack([np.linalg.norm(position[:, :2], axis=1), np.abs(turn[:, 2])], 1)


def test_the_calibration_caps_inliers_so_frames_with_more_than_it_saw_stay_covered():
    """Calibrated on frames of 100-300 inliers, a new route's frames of 400-800 inliers (the most confident)
    fall outside the 95% ball far more often than stated under the fit's own sigma times one factor; with
    sigma capped at the calibration frames' median count they stay inside as stated."""
    from eposenet_core.evaluation.geometric_inference import geometric_calibration
    from eposenet_core.runtime.uncertainty import chi3_radius, conformal_factor

    rng = np.random.default_rng(5)
    calibration_inliers, new_inliers = rng.integers(100, 300, 4000), rng.integers(400, 800, 4000)
    norms, raw, planar = correlated_frames(rng, calibration_inliers)
    fitted = geometric_calibration(norms, raw, calibration_inliers, planar)
    assert fitted["inlier_cap"] == pytest.approx(np.median(calibration_inliers))
    new_norms, new_raw, _ = correlated_frames(rng, new_inliers)
    radius = chi3_radius(0.95)
    for axis, name in enumerate(("position", "orientation")):
        sigma = np.stack([capped_sigma(r, n, fitted["inlier_cap"]) for r, n in zip(new_raw, new_inliers)])
        assert np.mean(new_norms[:, axis] <= radius * fitted[name] * sigma[:, axis]) >= 0.93
        uncapped = conformal_factor(norms[:, axis], raw[:, axis]) * new_raw[:, axis]
        assert np.mean(new_norms[:, axis] <= radius * uncapped) < 0.85
