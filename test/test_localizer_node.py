"""The localizer node on real rclpy over Fast DDS, in-process: encodings, bad input, never behind."""
import time

import cv2
import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import CompressedImage

from eposenet_core.data.image_codec import encode_compressed
from eposenet_ros.localizer import Localizer
from ros_harness import Graph, image_message, wait_until

RNG = np.random.default_rng(7)
PICTURE = RNG.integers(0, 256, size=(40, 48, 3), dtype=np.uint8)


def start(model, image_topic="image", cli_args=None, **params):
    graph = Graph(image_topic=image_topic)
    overrides = [Parameter("model_path", value=str(model)), Parameter("frame_id", value="test_map"),
                 Parameter("diagnostics_period", value=0.2)]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    node = graph.add(Localizer(context=graph.context, parameter_overrides=overrides, cli_args=cli_args))
    graph.wait_for_subscriber()
    return graph, node


@pytest.fixture
def localizer(tiny_model):
    graph, node = start(tiny_model, max_image_pixels=100_000)
    yield graph, node
    node.close()
    graph.close()


def pose_vector(p):
    o = p.pose.orientation
    return np.array([p.pose.position.x, p.pose.position.y, p.pose.position.z, o.w, o.x, o.y, o.z])


def yuv(rgb, uyvy):
    r, g, b = (rgb[..., i].astype(float) for i in range(3))
    y = 16 + 0.257 * r + 0.504 * g + 0.098 * b
    u = (128 - 0.148 * r - 0.291 * g + 0.439 * b)
    v = (128 + 0.439 * r - 0.368 * g - 0.071 * b)
    out = np.zeros(rgb.shape[:2] + (2,))
    chroma = np.where(np.arange(rgb.shape[1]) % 2 == 0, u, v)
    out[..., 0 if uyvy else 1] = chroma
    out[..., 1 if uyvy else 0] = y
    return np.clip(np.round(out), 0, 255).astype(np.uint8).tobytes()


def raw(encoding, width, height, step, data, stamp_ns, bigendian=0):
    msg = image_message(PICTURE[:1, :2], stamp_ns)
    msg.encoding, msg.width, msg.height, msg.step, msg.is_bigendian = encoding, width, height, step, bigendian
    msg.data = bytes(data)
    return msg


def every_encoding(stamp0):
    h, w = PICTURE.shape[:2]
    gray = cv2.cvtColor(PICTURE, cv2.COLOR_RGB2GRAY)  # what encode_image uses for mono8
    mono16 = gray.astype(np.uint16) * 257
    colour = ["rgb8", "bgr8", "rgba8", "bgra8", "mono8"]
    msgs = [image_message(PICTURE, stamp0 + i, enc) for i, enc in enumerate(colour)]
    msgs.append(raw("mono16", w, h, 2 * w, mono16.astype("<u2").tobytes(), stamp0 + 5, 0))
    msgs.append(raw("mono16", w, h, 2 * w, mono16.astype(">u2").tobytes(), stamp0 + 6, 1))
    msgs.append(raw("yuv422", w, h, 2 * w, yuv(PICTURE, True), stamp0 + 7))
    msgs.append(raw("yuv422_yuy2", w, h, 2 * w, yuv(PICTURE, False), stamp0 + 8))
    return msgs


def test_every_encoding_gives_a_pose_with_the_input_stamp(localizer):
    graph, node = localizer
    for msg in every_encoding(1_000_000_000):
        pose = graph.send_and_wait(msg)
        assert pose.header.frame_id == "test_map"
        assert (pose.header.stamp.sec, pose.header.stamp.nanosec) == (msg.header.stamp.sec, msg.header.stamp.nanosec)
        q = pose_vector(pose)[3:]
        assert abs(np.linalg.norm(q) - 1) < 1e-6 and q[0] >= 0
    for i, fmt in enumerate(["jpeg", "png"]):
        msg = CompressedImage()
        msg.header.stamp.sec, msg.header.stamp.nanosec = 2, 1000 + i
        msg.format = fmt
        msg.data = encode_compressed(PICTURE, fmt)
        assert graph.send_and_wait(msg, compressed=True).header.frame_id == "test_map"


def test_the_camera_is_subscribed_best_effort_by_default(localizer):
    """A camera driver publishes sensor data best effort; a reliable subscription would match none of it
    (the test peer publishes reliable, which either would match)."""
    from rclpy.qos import ReliabilityPolicy
    graph, node = localizer
    for topic in ("/image", "/image/compressed"):
        (info,) = node.get_subscriptions_info_by_topic(topic)
        assert info.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT


def test_a_raw_frame_larger_than_fast_dds_shared_memory_segment_is_warned_about(localizer):
    """The test peer publishes reliable, so a 640x480 frame arrives (and is then refused as too large for
    this node's max_image_pixels); the best-effort subscription is what makes it worth a warning."""
    graph, node = localizer
    assert "large_frame" not in node.logic._last_warning  # the small frames of the other tests
    large = image_message(np.zeros((480, 640, 3), np.uint8), 3_000_000_000)
    assert wait_until(lambda: (graph.image_pub.publish(large), "large_frame" in node.logic._last_warning)[1], 10.0)


def test_same_picture_in_any_colour_encoding_gives_the_same_pose(localizer):
    graph, _ = localizer
    poses = [pose_vector(graph.send_and_wait(image_message(PICTURE, 3_000_000_000 + i, enc)))
             for i, enc in enumerate(["rgb8", "bgr8", "rgba8", "bgra8"])]
    for p in poses[1:]:
        assert np.allclose(p, poses[0], atol=1e-6)
    # and the model does look at the picture: another picture gives another pose
    other = pose_vector(graph.send_and_wait(image_message(255 - PICTURE, 3_100_000_000)))
    assert not np.allclose(other, poses[0], atol=1e-4)
    # the mono variants give one pose among themselves
    mono = every_encoding(3_200_000_000)
    mono_poses = [pose_vector(graph.send_and_wait(m)) for m in (mono[4], mono[5], mono[6])]
    assert np.allclose(mono_poses[1], mono_poses[0], atol=1e-5) and np.allclose(mono_poses[2], mono_poses[0], atol=1e-5)


def test_padded_step_gives_the_same_pose(localizer):
    graph, _ = localizer
    plain = image_message(PICTURE, 4_000_000_000)
    h, w = PICTURE.shape[:2]
    padded_rows = np.zeros((h, 3 * w + 16), np.uint8)
    padded_rows[:, : 3 * w] = PICTURE.reshape(h, 3 * w)
    padded_rows[:, 3 * w:] = 200
    padded = raw("rgb8", w, h, 3 * w + 16, padded_rows.tobytes(), 4_000_000_001)
    assert np.allclose(pose_vector(graph.send_and_wait(plain)), pose_vector(graph.send_and_wait(padded)), atol=1e-6)


def bad_frames(stamp):
    h, w = PICTURE.shape[:2]
    good = image_message(PICTURE, stamp).data
    return [
        ("unknown_encoding", raw("bayer_grbg8", w, h, w, good, stamp)),
        ("short_data", raw("rgb8", w, h, 3 * w, bytes(good)[:-10], stamp)),
        ("zero_size", raw("rgb8", 0, h, 0, b"", stamp)),
        ("bad_step", raw("rgb8", w, h, w, good, stamp)),
        ("too_large", image_message(np.zeros((400, 300, 3), np.uint8), stamp)),
    ]


def test_each_bad_frame_is_rejected_and_the_next_good_one_localized(localizer):
    graph, node = localizer
    for i, (reason, msg) in enumerate(bad_frames(5_000_000_000)):
        graph.image_pub.publish(msg)
        assert wait_until(lambda: node.logic.stats.rejected.get(reason, 0) == 1), reason
        good = image_message(PICTURE, 5_100_000_000 + i)
        assert graph.send_and_wait(good).header.frame_id == "test_map"
    broken = CompressedImage()
    broken.header.stamp.sec = 6
    broken.format, broken.data = "jpeg", b"\xff\xd8\xff garbage"
    graph.compressed_pub.publish(broken)
    assert wait_until(lambda: node.logic.stats.rejected.get("bad_compressed", 0) == 1)
    graph.send_and_wait(image_message(PICTURE, 6_100_000_000))
    values = dict(node.logic.stats.report(node.logic.slot.dropped))
    assert values["frames_rejected"] == "6" and values["rejected_bad_step"] == "1"


def test_diagnostics_carry_rates_counts_and_timings(localizer):
    from diagnostic_msgs.msg import DiagnosticArray
    graph, node = localizer
    received = []
    graph.node.create_subscription(DiagnosticArray, "/diagnostics", received.append, 10)
    for i in range(3):
        graph.send_and_wait(image_message(PICTURE, 7_000_000_000 + i))
    assert wait_until(lambda: any(dict((v.key, v.value) for v in a.status[0].values).get("frames_localized") == "3"
                                  for a in received))
    keys = {v.key for v in received[-1].status[0].values}
    assert {"input_rate_hz", "processed_rate_hz", "frames_dropped", "frames_rejected", "inference_ms_mean",
            "inference_ms_p95", "latency_ms_mean", "latency_ms_p95"} <= keys


def test_pose_with_covariance_has_the_configured_diagonal(tiny_model):
    from geometry_msgs.msg import PoseWithCovarianceStamped
    graph, node = start(tiny_model, position_variance=0.5, orientation_variance=0.02)
    try:
        got = []
        graph.node.create_subscription(PoseWithCovarianceStamped, "pose_with_covariance", got.append, 10)
        assert wait_until(lambda: graph.node.count_publishers("/pose_with_covariance") > 0)
        time.sleep(0.5)
        graph.send_and_wait(image_message(PICTURE, 8_000_000_000))
        assert wait_until(lambda: bool(got))
        cov = np.array(got[0].pose.covariance).reshape(6, 6)
        assert np.allclose(np.diag(cov), [0.5, 0.5, 0.5, 0.02, 0.02, 0.02])
        assert np.count_nonzero(cov - np.diag(np.diag(cov))) == 0
    finally:
        node.close()
        graph.close()


def test_nan_pose_is_rejected_and_the_node_keeps_running(nan_model):
    graph, node = start(nan_model)
    try:
        graph.image_pub.publish(image_message(PICTURE, 9_000_000_000))
        assert wait_until(lambda: node.logic.stats.rejected.get("nan_pose", 0) == 1)
        assert graph.poses == []
        assert node.context.ok()
    finally:
        node.close()
        graph.close()


class WrappedModel:
    """The node's model behind a stand-in network call, to give inference a cost or a fault."""

    def __init__(self, model):
        self.model = model
        self.preprocessing, self.metadata, self.device = model.preprocessing, model.metadata, model.device


class FailingOnce(WrappedModel):
    """Raises once, as a CUDA or OpenCV fault inside inference would."""

    failed = False

    def predict(self, batch, views=None):
        if not self.failed:
            self.failed = True
            raise RuntimeError("injected fault in the forward pass")
        return self.model.predict(batch, views)


class Slow(WrappedModel):
    """A network that takes 30 ms per frame, as a full-size one does on a robot's CPU."""

    def predict(self, batch, views=None):
        time.sleep(0.03)
        return self.model.predict(batch, views)


def test_a_flood_keeps_only_the_newest_frame(localizer):
    graph, node = localizer
    node.logic.estimator.model = Slow(node.logic.estimator.model)
    graph.send_and_wait(image_message(PICTURE, 10_000_000_000))  # warm up
    n = 60
    start_time = time.monotonic()
    for i in range(n):
        graph.image_pub.publish(image_message(PICTURE, 11_000_000_000 + i))
    sent_at = time.monotonic()
    last = (11, n - 1)
    assert wait_until(lambda: any((p.header.stamp.sec, p.header.stamp.nanosec) == last for p in graph.poses))
    answered_after = time.monotonic() - sent_at
    flood = [p for p in graph.poses if p.header.stamp.sec == 11]
    assert node.logic.slot.dropped > 0
    assert len(flood) < n
    # the newest frame is always answered, and soon: no backlog of old frames ahead of it
    mean_inference = float(np.mean(node.logic.stats.inference_s))
    assert answered_after < 3 * mean_inference + 1.0, (answered_after, mean_inference, time.monotonic() - start_time)


def test_the_node_inference_path_runs_without_torch_or_escnn(tiny_model):
    """On a robot an ONNX model needs onnxruntime, numpy and OpenCV: torch and escnn are never imported."""
    import subprocess
    import sys
    code = ("import sys; sys.modules['torch'] = None; sys.modules['escnn'] = None\n"
            "import numpy as np\nfrom eposenet_ros.pose_estimator import PoseEstimator\n"
            f"e = PoseEstimator({str(tiny_model)!r})\n"
            "print(e.estimate_rgb(np.zeros((40, 48, 3), np.uint8)).quaternion.shape)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(4,)"


def test_torchscript_model_is_refused_unless_allowed(tiny_torchscript):
    from eposenet_ros.localizer import StartupError
    graph = Graph()
    try:
        with pytest.raises(StartupError, match="TorchScript file, which is code"):
            Localizer(context=graph.context, parameter_overrides=[Parameter("model_path", value=str(tiny_torchscript))])
    finally:
        graph.close()
    graph, node = start(tiny_torchscript, allow_torchscript=True)
    try:
        assert graph.send_and_wait(image_message(PICTURE, 15_000_000_000)).header.frame_id == "test_map"
    finally:
        node.close()
        graph.close()


def test_a_sliver_frame_and_a_fault_in_inference_do_not_silence_the_node(tiny_model):
    """A 1 x 1,048,576 mono8 frame (within max_image_pixels) and an exception in the model: each is
    counted under its own reason and the valid frames after it are still answered."""
    graph, node = start(tiny_model)
    try:
        sliver = image_message(np.zeros((1, 1_048_576, 3), np.uint8), 12_000_000_000, "mono8")
        graph.image_pub.publish(sliver)
        assert wait_until(lambda: node.logic.stats.rejected.get("extreme_aspect_ratio", 0) == 1)
        graph.send_and_wait(image_message(PICTURE, 12_100_000_000))
        node.logic.estimator.model = FailingOnce(node.logic.estimator.model)
        graph.image_pub.publish(image_message(PICTURE, 12_200_000_000))
        assert wait_until(lambda: node.logic.stats.rejected.get("internal_error", 0) == 1)
        for i in range(3):
            graph.send_and_wait(image_message(PICTURE, 12_300_000_000 + i))
    finally:
        node.close()
        graph.close()


def test_compressed_subscription_follows_the_remapped_image_topic(tiny_model):
    graph, node = start(tiny_model, image_topic="/camera/image_raw",
                        cli_args=["--ros-args", "-r", "image:=/camera/image_raw"])
    try:
        assert node.logic.compressed_topic == "/camera/image_raw/compressed"
        assert wait_until(lambda: graph.compressed_pub.get_subscription_count() > 0)
        msg = CompressedImage()
        msg.header.stamp.sec = 13
        msg.format, msg.data = "jpeg", encode_compressed(PICTURE, "jpeg")
        assert graph.send_and_wait(msg, compressed=True).header.stamp.sec == 13
    finally:
        node.close()
        graph.close()


def test_diagnostics_warn_only_while_frames_are_being_rejected(localizer):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    graph, node = localizer
    levels = []
    graph.node.create_subscription(DiagnosticArray, "/diagnostics", lambda a: levels.append(a.status[0].level), 10)
    for k in range(node.logic.state.threshold):  # OK needs the node localized first (test_localizer_nav2.py)
        graph.send_and_wait(image_message(PICTURE, 13_900_000_000 + k))
    assert wait_until(lambda: DiagnosticStatus.OK in levels)
    graph.image_pub.publish(image_message(np.zeros((400, 300, 3), np.uint8), 14_000_000_000))
    assert wait_until(lambda: DiagnosticStatus.WARN in levels)
    graph.send_and_wait(image_message(PICTURE, 14_100_000_000))
    warned_at = levels.index(DiagnosticStatus.WARN)
    assert wait_until(lambda: DiagnosticStatus.OK in levels[warned_at + 1:])


def test_numeric_parameters_take_integer_literals_and_refuse_other_types(tiny_model):
    from eposenet_ros.localizer import StartupError
    graph, node = start(tiny_model, diagnostics_period=2, position_variance=1)
    try:
        assert node.logic.diagnostics_period == 2.0
        assert node.logic.covariance[0, 0] == 1.0
    finally:
        node.close()
    try:
        for value in ("fast", 0.0):
            with pytest.raises(StartupError, match="diagnostics_period"):
                Localizer(context=graph.context, parameter_overrides=[
                    Parameter("model_path", value=str(tiny_model)), Parameter("diagnostics_period", value=value)])
    finally:
        graph.close()


def numeric_base_jacobian(t_cam, q_cam, mount_t, mount_q, eps=1e-6):
    """d(base pose)/d(camera pose) by finite differences with 4x4 matrices: perturbations are translations
    and small rotations about the map axes through the pose's own origin (PoseWithCovariance's convention)."""
    from eposenet_core import geometry

    camera_in_base = geometry.pose_to_matrix(mount_t, mount_q)

    def base_of(camera):
        return camera @ np.linalg.inv(camera_in_base)

    reference = base_of(geometry.pose_to_matrix(t_cam, q_cam))
    jacobian = np.zeros((6, 6))
    for i in range(6):
        delta = np.eye(4)
        if i < 3:
            delta[i, 3] = eps
        else:
            delta[:3, :3] = geometry.quaternion_to_matrix(geometry.quaternion_from_axis_angle(np.eye(3)[i - 3], eps))
        m = geometry.pose_to_matrix(t_cam, q_cam)
        m[:3, :3] = delta[:3, :3] @ m[:3, :3]  # rotated about the map axes through the camera centre
        m[:3, 3] += delta[:3, 3]
        perturbed = base_of(m)
        d_rot = perturbed[:3, :3] @ reference[:3, :3].T
        jacobian[:3, i] = (perturbed[:3, 3] - reference[:3, 3]) / eps
        jacobian[3:, i] = np.array([d_rot[2, 1] - d_rot[1, 2], d_rot[0, 2] - d_rot[2, 0], d_rot[1, 0] - d_rot[0, 1]]) \
            / (2 * eps)
    return reference, jacobian


def test_camera_mounting_publishes_the_base_pose_and_its_covariance(tiny_model):
    from geometry_msgs.msg import PoseWithCovarianceStamped

    from eposenet_core import geometry

    # an optical frame on a base, turned 20 deg; its (x, y, z, w) and (w, x, y, z) readings differ
    mount_t, mount_xyzw = [0.2, -0.1, 0.5], [-0.579228, -0.40558, -0.40558, 0.579228]
    graph, node = start(tiny_model, camera_mounting=[*mount_t, *mount_xyzw], position_variance=0.04,
                        orientation_variance=0.01)
    try:
        got = []
        graph.node.create_subscription(PoseWithCovarianceStamped, "pose_with_covariance", got.append, 10)
        assert wait_until(lambda: graph.node.count_publishers("/pose_with_covariance") > 0)
        time.sleep(0.5)
        pose = graph.send_and_wait(image_message(PICTURE, 16_000_000_000))
        assert wait_until(lambda: bool(got))
        camera = node.logic.estimator.estimate_rgb(PICTURE)
        mount_q = np.array([mount_xyzw[3], *mount_xyzw[:3]])
        expected, jacobian = numeric_base_jacobian(camera.position, camera.quaternion, np.array(mount_t), mount_q)
        assert np.allclose(pose_vector(pose)[:3], expected[:3, 3], atol=1e-5)
        got_q = pose_vector(pose)[3:]
        assert geometry.orientation_error_deg(got_q, geometry.matrix_to_quaternion(expected[:3, :3])) < 1e-3
        covariance = np.array(got[0].pose.covariance).reshape(6, 6)
        camera_covariance = np.diag([0.04] * 3 + [0.01] * 3)
        assert np.allclose(covariance, jacobian @ camera_covariance @ jacobian.T, atol=1e-6)
        assert np.abs(covariance[:3, 3:]).max() > 1e-3  # the lever arm couples position and orientation
    finally:
        node.close()
        graph.close()


@pytest.mark.parametrize("name,value,error,match", [
    ("image_qos", "fast", "StartupError", "image_qos must be sensor_data or reliable"),
    ("num_threads", "many", "ParameterException", "num_threads"),
    ("num_threads", 300, "ParameterException", "num_threads"),
])
def test_bad_parameters_stop_the_start(tiny_model, name, value, error, match):
    """The node's own checks raise StartupError, rclpy's type and range checks a ParameterException: the
    two kinds run_node reports in one line (test_localizer_process runs one of each as a process)."""
    import rclpy.exceptions
    from eposenet_ros.localizer import StartupError
    kind = StartupError if error == "StartupError" else rclpy.exceptions.ParameterException
    graph = Graph()
    try:
        with pytest.raises(kind, match=match):
            Localizer(context=graph.context, parameter_overrides=[
                Parameter("model_path", value=str(tiny_model)), Parameter(name, value=value)])
    finally:
        graph.close()


def test_a_bad_seed_topic_or_a_checkpoint_without_torch_is_a_startup_error(tiny_model, monkeypatch):
    """rclpy's own exceptions for these would end the node with a traceback instead of one line."""
    import eposenet_ros.localizer as localizer
    from eposenet_ros.localizer import StartupError
    graph = Graph()
    try:
        with pytest.raises(StartupError, match="initialpose_topic '/initialpose/' is not a topic name"):
            Localizer(context=graph.context, parameter_overrides=[
                Parameter("model_path", value=str(tiny_model)), Parameter("initialpose_topic", value="/initialpose/")])

        def without_torch(*args):
            raise ModuleNotFoundError("No module named 'torch'")

        monkeypatch.setattr(localizer, "PoseEstimator", without_torch)
        with pytest.raises(StartupError, match="No module named 'torch'; export an ONNX file"):
            Localizer(context=graph.context, parameter_overrides=[Parameter("model_path", value="run/best.ckpt")])
    finally:
        graph.close()


def test_a_bad_mounting_is_a_startup_error(tiny_model):
    from eposenet_ros.localizer import StartupError
    graph = Graph()
    try:
        for value in ([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0], [1.0, 2.0]):
            with pytest.raises(StartupError, match="camera_mounting"):
                Localizer(context=graph.context, parameter_overrides=[
                    Parameter("model_path", value=str(tiny_model)), Parameter("camera_mounting", value=value)])
    finally:
        graph.close()


@pytest.fixture(scope="module")
def retrieval_model(tmp_path_factory):
    """The tiny model with three retrieval frames, PICTURE first at position (1, 2, 3), and a fusion rule
    that answers the nearest frame's pose."""
    from conftest import tiny_payload
    from eposenet_core.runtime.model_files import TorchPoseModel, model_from_checkpoint, save_onnx
    from eposenet_core.runtime.retrieval import Fusion, RetrievalDatabase

    payload = tiny_payload()
    model, preprocessing = model_from_checkpoint(payload)
    dense = TorchPoseModel(model.export(), preprocessing, {})
    frames = [PICTURE, *RNG.integers(0, 256, size=(2, 40, 48, 3), dtype=np.uint8)]
    values = dense.run(np.concatenate([preprocessing.for_inference(f) for f in frames]))
    database = RetrievalDatabase.build(values["descriptor"], values["roll_phase"],
                                       np.array([[1.0, 2.0, 3.0], [5.0, 5.0, 5.0], [-5.0, -5.0, -5.0]]),
                                       np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)))
    database.fusion = Fusion(1, 1.0, 1.0)
    path = tmp_path_factory.mktemp("retrieval") / "model.onnx"
    save_onnx(payload, path, database)
    return path


@pytest.mark.parametrize("refine", [True, False])
def test_the_node_publishes_the_refined_pose_unless_told_not_to(retrieval_model, refine):
    from eposenet_core.runtime.onnx_runner import OnnxPoseModel

    graph, node = start(retrieval_model, refine_pose=refine)
    try:
        published = pose_vector(graph.send_and_wait(image_message(PICTURE, 3_000_000_000)))
    finally:
        node.close()
        graph.close()
    model = OnnxPoseModel(retrieval_model)
    regression = model.predict_variants(model.preprocessing.for_inference(PICTURE))["regression"].position[0]
    expected = [1.0, 2.0, 3.0] if refine else regression
    assert np.allclose(published[:3], expected, atol=1e-3)
    assert not np.allclose(regression, [1.0, 2.0, 3.0], atol=0.1)  # the two answers differ: the test can fail
