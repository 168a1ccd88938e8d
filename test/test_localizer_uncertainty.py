"""Per-frame covariance, the relocalization seed and the mounting sources, on real rclpy over Fast DDS."""
import importlib.util
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseWithCovarianceStamped
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from eposenet_core.runtime.loader import load_pose_model
from eposenet_ros.localizer import Localizer
from eposenet_ros.localizer_parameters import StartupError
from conftest import TINY_CALIBRATION, tiny_payload
from ros_harness import Graph, image_message, wait_until

RNG = np.random.default_rng(11)
# x, y, z, w of a unit quaternion whose components differ, so reading them in another order is another rotation
ASYMMETRIC_XYZW = tuple(float(v) for v in np.array([0.1, 0.2, 0.3, 0.9]) / np.linalg.norm([0.1, 0.2, 0.3, 0.9]))
FRAMES = [RNG.integers(0, 256, size=(40, 48, 3), dtype=np.uint8) for _ in range(3)]


def start(model, **params):
    graph = Graph()
    overrides = [Parameter("model_path", value=str(model)), Parameter("diagnostics_period", value=0.2)]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    node = graph.add(Localizer(context=graph.context, parameter_overrides=overrides))
    graph.wait_for_subscriber()
    return graph, node


def record(graph, topic, durable=False):
    got = []
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL if durable else DurabilityPolicy.VOLATILE)
    graph.node.create_subscription(PoseWithCovarianceStamped, topic, got.append, qos)
    assert wait_until(lambda: graph.node.count_publishers(topic) > 0)
    time.sleep(0.5)
    return got


def expected_covariance(model_path, rgb):
    """The covariance computed without the loader: the network's raw log-scales from onnxruntime, times the
    factors the fixture was built with (not the ones the file says it carries)."""
    import onnxruntime

    session = onnxruntime.InferenceSession(str(model_path))
    batch = load_pose_model(model_path).preprocessing.for_inference(rgb)
    s_t, s_q = session.run(["log_scale"], {session.get_inputs()[0].name: batch})[0][0]
    sigma_t, sigma_q = TINY_CALIBRATION["position"] * np.exp(s_t), TINY_CALIBRATION["orientation"] * np.exp(s_q)
    return np.diag([sigma_t ** 2] * 3 + [sigma_q ** 2] * 3)


def test_each_frame_gets_the_models_own_covariance(uncertain_model):
    graph, node = start(uncertain_model)
    try:
        got = record(graph, "/pose_with_covariance")
        for k, frame in enumerate(FRAMES[:2]):
            graph.send_and_wait(image_message(frame, 20_000_000_000 + k))
        assert wait_until(lambda: len({m.header.stamp.nanosec for m in got}) >= 2)
        by_stamp = {m.header.stamp.nanosec: np.array(m.pose.covariance).reshape(6, 6) for m in got}
        first, second = by_stamp[0], by_stamp[1]
        assert np.allclose(first, expected_covariance(uncertain_model, FRAMES[0]), rtol=1e-4, atol=1e-9)
        assert np.allclose(second, expected_covariance(uncertain_model, FRAMES[1]), rtol=1e-4, atol=1e-9)
        assert abs(first[0, 0] - second[0, 0]) > 0.01 * first[0, 0]  # not one constant for every frame
        assert not np.allclose(first, node.logic.covariance)  # the fixed fallback is not what went out
    finally:
        node.close()
        graph.close()


def test_a_model_without_uncertainty_keeps_the_fixed_covariance(tiny_model):
    graph, node = start(tiny_model, position_variance=0.09, orientation_variance=0.02)
    try:
        got = record(graph, "/pose_with_covariance")
        graph.send_and_wait(image_message(FRAMES[0], 21_000_000_000))
        assert wait_until(lambda: bool(got))
        assert np.allclose(np.array(got[0].pose.covariance).reshape(6, 6), np.diag([0.09] * 3 + [0.02] * 3))
    finally:
        node.close()
        graph.close()


def test_the_seed_is_published_once_and_only_when_confident(fitted_model):
    """One seed, from the first frame below the limits, with pose_with_covariance's covariance widened by the
    fit's (x, y, yaw) 99% distance over 3 (3.5 in fitted_model): AMCL's 3 sigma holds 99% of the calibration
    frames."""
    model = load_pose_model(fitted_model)
    sigmas = [model.predict(model.preprocessing.for_inference(f)).sigma[0] for f in FRAMES]
    # a threshold between the frames: the first frame is too uncertain, the later ones qualify
    position_limit = float(np.sort([s[0] for s in sigmas])[1]) * 1.0001
    order = sorted(range(3), key=lambda k: -sigmas[k][0])  # the least confident frame goes first
    graph, node = start(fitted_model, initialpose_topic="/initialpose",
                        initialpose_max_position_sigma=position_limit, initialpose_max_orientation_sigma=10.0)
    try:
        seeds = record(graph, "/initialpose", durable=True)
        poses = record(graph, "/pose_with_covariance")
        for i, k in enumerate(order + order):
            graph.send_and_wait(image_message(FRAMES[k], 22_000_000_000 + 10 * i + k))
        assert wait_until(lambda: len(poses) >= 6)
        time.sleep(0.5)
        assert len(seeds) == 1
        seeded = seeds[0]
        assert seeded.header.stamp.nanosec % 10 == order[1]  # the first frame below the threshold
        match = [p for p in poses if p.header.stamp == seeded.header.stamp]
        assert match
        published = np.array(match[0].pose.covariance).reshape(6, 6)
        assert np.allclose(np.array(seeded.pose.covariance).reshape(6, 6), published * (3.5 / 3.0) ** 2, rtol=1e-6)
    finally:
        node.close()
        graph.close()


def test_the_seed_is_the_base_pose_with_its_wider_covariance_through_the_lever_arm(fitted_model):
    """With a mounting whose lever arm is long, the seed is pose_with_covariance's base pose, and its covariance
    the camera's widened one carried through the same arm: pose_with_covariance's times (3.5/3)^2 (both linear
    in the camera's covariance), not the camera's own."""
    mounting = [0.4, -0.2, 1.1, *ASYMMETRIC_XYZW]
    graph, node = start(fitted_model, initialpose_topic="/initialpose", initialpose_max_position_sigma=1e6,
                        initialpose_max_orientation_sigma=10.0, camera_mounting=mounting)
    try:
        seeds = record(graph, "/initialpose", durable=True)
        poses = record(graph, "/pose_with_covariance")
        graph.send_and_wait(image_message(FRAMES[0], 25_000_000_000))
        assert wait_until(lambda: bool(seeds) and bool(poses))
        seed, published = seeds[0].pose, poses[0].pose
        for field in ("x", "y", "z"):
            assert getattr(seed.pose.position, field) == pytest.approx(getattr(published.pose.position, field))
        covariance = np.array(published.covariance).reshape(6, 6)
        assert np.allclose(np.array(seed.covariance).reshape(6, 6), covariance * (3.5 / 3.0) ** 2, rtol=1e-6)
        camera = expected_covariance(fitted_model, FRAMES[0]) @ np.diag([4.0] * 3 + [0.25] * 3)
        assert not np.allclose(covariance, camera, rtol=1e-3)  # the lever arm moved it off the camera's
    finally:
        node.close()
        graph.close()


@pytest.mark.parametrize("name,value,match", [("initialpose_topic", "/initialpose", "--uncertainty"),
                                              ("gate_max_position_sigma", 0.5, "gate_max_position_sigma")])
def test_a_seed_or_a_gate_needs_a_model_with_uncertainty(tiny_model, name, value, match):
    graph = Graph()
    try:
        with pytest.raises(StartupError, match=match):
            Localizer(context=graph.context, parameter_overrides=[
                Parameter("model_path", value=str(tiny_model)), Parameter(name, value=value)])
    finally:
        graph.close()


def test_mounting_from_tf_without_tf2_ros_is_one_clear_error(tiny_model):
    if importlib.util.find_spec("tf2_ros") is not None:
        pytest.skip("tf2_ros is installed here: the TF path runs instead of the error")
    graph = Graph()
    try:
        with pytest.raises(StartupError, match="tf2_ros"):
            Localizer(context=graph.context, parameter_overrides=[
                Parameter("model_path", value=str(tiny_model)), Parameter("mounting_from_tf", value=True)])
        with pytest.raises(StartupError, match="not both"):
            Localizer(context=graph.context, parameter_overrides=[
                Parameter("model_path", value=str(tiny_model)), Parameter("mounting_from_tf", value=True),
                Parameter("camera_mounting", value=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])])
    finally:
        graph.close()


def test_a_tf_transform_is_the_same_mounting_as_the_parameter():
    from geometry_msgs.msg import Transform

    from eposenet_core.runtime.mounting import Mounting
    from eposenet_ros.tf_mounting import mounting_from_transform

    transform = Transform()
    transform.translation.x, transform.translation.y, transform.translation.z = 0.2, -0.1, 0.5
    r = transform.rotation
    # asymmetric: read as w, x, y, z instead of x, y, z, w it is another rotation (0.5, -0.5, 0.5, -0.5 is not)
    r.x, r.y, r.z, r.w = ASYMMETRIC_XYZW
    from_tf = mounting_from_transform(transform)
    from_parameter = Mounting.from_parameter([0.2, -0.1, 0.5, *ASYMMETRIC_XYZW])
    assert np.allclose(from_tf.position, from_parameter.position)
    assert np.allclose(from_tf.quaternion, from_parameter.quaternion)
    assert np.allclose(from_tf.quaternion, [ASYMMETRIC_XYZW[3], *ASYMMETRIC_XYZW[:3]])  # (w, x, y, z) inside


def test_tf_mounting_rejects_frames_until_tf_knows_the_camera_then_uses_the_lookup():
    """Through a real TF buffer: a static transform base_link -> camera, published on /tf_static, becomes the
    mounting; before it arrives the frame is rejected. Runs where tf2_ros is installed (a system ROS 2)."""
    tf2_ros = pytest.importorskip("tf2_ros", reason="tf2_ros comes with a system ROS 2, not the PyPI wheels")
    from geometry_msgs.msg import TransformStamped

    from eposenet_core.runtime.mounting import Mounting
    from eposenet_ros.pose_estimator import RejectedFrame
    from eposenet_ros.tf_mounting import TfMounting

    graph = Graph()
    try:
        mounting = TfMounting(graph.node, "base_link")
        with pytest.raises(RejectedFrame):
            mounting.mounting_for("camera_optical")
        stamped = TransformStamped()
        stamped.header.frame_id, stamped.child_frame_id = "base_link", "camera_optical"
        stamped.header.stamp = graph.node.get_clock().now().to_msg()
        t, r = stamped.transform.translation, stamped.transform.rotation
        t.x, t.y, t.z = 0.2, -0.1, 0.5
        r.x, r.y, r.z, r.w = ASYMMETRIC_XYZW
        broadcaster = tf2_ros.StaticTransformBroadcaster(graph.node)
        broadcaster.sendTransform(stamped)

        def known():
            try:
                return mounting.mounting_for("camera_optical")
            except RejectedFrame:
                return None

        assert wait_until(lambda: known() is not None), "the static transform never reached the buffer"
        expected = Mounting.from_parameter([0.2, -0.1, 0.5, *ASYMMETRIC_XYZW])
        assert np.allclose(known().position, expected.position)
        assert np.allclose(known().quaternion, expected.quaternion)
        mounting.close()
    finally:
        graph.close()


@pytest.mark.parametrize("calibration", [None, {"position": 0.0, "orientation": 1.3},
                                         {"position": float("nan"), "orientation": 1.3},
                                         {"position": 0.7, "orientation": 1.3, "covariance": {"levels": [0.95]}}])
def test_a_model_whose_calibration_is_missing_or_broken_is_refused_in_one_line(tmp_path, calibration):
    from eposenet_core.runtime.model_files import save_onnx

    payload = tiny_payload(uncertainty=True)
    payload["uncertainty_calibration"] = calibration
    path = tmp_path / "uncalibrated.onnx"
    save_onnx(payload, path)
    graph = Graph()
    try:
        with pytest.raises(StartupError, match="carries no calibration|not finite and positive|malformed covariance"
                           ) as refused:
            Localizer(context=graph.context, parameter_overrides=[Parameter("model_path", value=str(path))])
    finally:
        graph.close()
    assert "\n" not in str(refused.value)


def test_the_gate_keeps_lost_frames_off_pose_counts_them_and_never_seeds_from_them(uncertain_model):
    """A position gate between the frames' sigmas: the least confident frame (sent first) goes out only on
    pose_with_covariance, /diagnostics counts it and turns WARN, and the seed, which would take any frame here,
    comes from the next one; a frame below the gate is on both topics. The orientation gate, set above every
    frame's sigma, must reach the gate as itself (ConfidenceGate's own tests cover what each limit does)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    model = load_pose_model(uncertain_model)
    sigmas = [model.predict(model.preprocessing.for_inference(f)).sigma[0] for f in FRAMES]
    order = sorted(range(3), key=lambda k: -sigmas[k][0])
    gate = float(sigmas[order[0]][0] + sigmas[order[1]][0]) / 2  # only the least confident frame is above it
    orientation_gate = 2.0 * max(float(s[1]) for s in sigmas)
    graph, node = start(uncertain_model, gate_max_position_sigma=gate, gate_max_orientation_sigma=orientation_gate,
                        initialpose_topic="/initialpose", initialpose_max_position_sigma=1e6,
                        initialpose_max_orientation_sigma=10.0)
    try:
        assert (node.logic.gate.max_position_sigma, node.logic.gate.max_orientation_sigma) == (gate, orientation_gate)
        seeds = record(graph, "/initialpose", durable=True)
        with_cov = record(graph, "/pose_with_covariance")
        diagnostics = []
        graph.node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
        for i, k in enumerate(order):
            stamp = 23_000_000_000 + 10 * i + k
            if i == 0:  # gated: no pose answers it, so wait for its pose_with_covariance instead
                graph.image_pub.publish(image_message(FRAMES[k], stamp))
                assert wait_until(lambda: any(m.header.stamp.nanosec % 10 == k for m in with_cov))
            else:
                graph.send_and_wait(image_message(FRAMES[k], stamp))
        assert wait_until(lambda: len(with_cov) >= 3)
        time.sleep(0.5)
        assert sorted(p.header.stamp.nanosec % 10 for p in graph.poses) == sorted(order[1:])
        assert len(seeds) == 1 and seeds[0].header.stamp.nanosec % 10 == order[1]

        def lost_reported():
            for array in diagnostics:
                for status in array.status:
                    values = {v.key: v.value for v in status.values}
                    if values.get("frames_gated") == "1" and status.level == DiagnosticStatus.WARN \
                            and "lost: 1 frames above the gate" in status.message:
                        return True
            return False

        assert wait_until(lost_reported)
    finally:
        node.close()
        graph.close()


@pytest.mark.parametrize("kind", ["variance", "quantile"])
def test_the_covariance_parameter_publishes_the_variance_matched_or_the_quantile_covariance(fitted_model, kind):
    """By default the fit's ratios scale every frame's sigma (its covariance by their squares) and
    /diagnostics states the fit's 95% thresholds; covariance:=quantile publishes the calibrated sigma as is
    and states none."""
    from diagnostic_msgs.msg import DiagnosticArray

    graph, node = start(fitted_model, **({} if kind == "variance" else {"covariance": "quantile"}))
    try:
        got = record(graph, "/pose_with_covariance")
        diagnostics = []
        graph.node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
        graph.send_and_wait(image_message(FRAMES[0], 24_000_000_000))
        assert wait_until(lambda: bool(got) and bool(diagnostics))
        scale = np.diag([4.0] * 3 + [0.25] * 3) if kind == "variance" else np.eye(6)
        expected = expected_covariance(fitted_model, FRAMES[0]) @ scale
        assert np.allclose(np.array(got[0].pose.covariance).reshape(6, 6), expected, rtol=1e-4, atol=1e-9)
        values = {v.key: v.value for v in diagnostics[-1].status[0].values}
        stated = {k: float(v) for k, v in values.items() if "rejection_threshold" in k}
        assert stated == ({"pose0_rejection_threshold_95": 3.6, "position_rejection_threshold_95": 2.8,
                           "planar_rejection_threshold_95": 2.9} if kind == "variance" else {})
    finally:
        node.close()
        graph.close()


def test_a_file_without_a_covariance_fit_goes_out_with_its_quantile_covariance(uncertain_model):
    graph, node = start(uncertain_model)
    try:
        assert node.logic.published.unfitted == ["regression"]  # the tiny model carries no retrieval data
        assert node.logic.published.thresholds() == {}
    finally:
        node.close()
        graph.close()


@pytest.mark.parametrize("name, value, match", [("covariance", "variances", "covariance must be variance or quantile"),
                                                ("rejection_level", 0.925, "rejection_level must be one of"),
                                                ("gate_dimensions", "2d", "gate_dimensions must be pose or planar")])
def test_a_bad_covariance_parameter_is_one_line(tiny_model, name, value, match):
    graph = Graph()
    try:
        with pytest.raises(StartupError, match=match) as refused:
            Localizer(context=graph.context, parameter_overrides=[Parameter("model_path", value=str(tiny_model)),
                                                                  Parameter(name, value=value)])
    finally:
        graph.close()
    assert "\n" not in str(refused.value)
