"""What Nav2 set-ups ask of the node, on real rclpy over Fast DDS: relocalize on demand (std_srvs/Trigger) and
the latched localized state with its hysteresis."""
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseWithCovarianceStamped
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from eposenet_core import geometry
from eposenet_core.runtime.loader import load_pose_model
from eposenet_core.runtime.mounting import Mounting
from eposenet_core.runtime.uncertainty import covariance_6x6
from eposenet_ros.confidence_gate import fused_sigma
from eposenet_ros.localizer import Localizer
from eposenet_ros.localizer_parameters import StartupError
from eposenet_ros.managed_localizer import ManagedLocalizer
from ros_harness import Graph, call, image_message, wait_until

RNG = np.random.default_rng(17)
FRAMES = [RNG.integers(0, 256, size=(40, 48, 3), dtype=np.uint8) for _ in range(3)]
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def position_sigmas(model_file, mounting=None):
    """The frames' indices, least confident in position first, and their position sigmas as the gate tests them
    (with ``mounting``, the base pose's)."""
    model = load_pose_model(model_file)
    sigmas = []
    for frame in FRAMES:
        answer = model.predict(model.preprocessing.for_inference(frame))
        covariance = covariance_6x6(answer.sigma[0])
        if mounting is not None:
            covariance = Mounting.from_parameter(mounting).base_covariance(covariance, answer.quaternion[0])
        sigmas.append(float(fused_sigma(covariance)[0]))
    order = sorted(range(3), key=lambda k: -sigmas[k])
    return order, [sigmas[k] for k in order]


@pytest.fixture(scope="module")
def by_confidence(uncertain_model):
    """The frames' indices, least confident in position first, and their position sigmas."""
    return position_sigmas(uncertain_model)


def between(sigmas):
    """A limit below the least confident frame's position sigma and above the others'."""
    return (sigmas[0] + sigmas[1]) / 2


def start(model, node_class=Localizer, **params):
    graph = Graph()
    overrides = [Parameter("model_path", value=str(model)), Parameter("diagnostics_period", value=0.2)]
    node = graph.add(node_class(context=graph.context, parameter_overrides=overrides + [
        Parameter(k, value=v) for k, v in params.items()]))
    return graph, node


def subscribe(graph, message_type, topic, qos):
    got = []
    graph.node.create_subscription(message_type, topic, got.append, qos)
    return got


def send(graph, with_cov, frame, stamp_ns):
    """Publish a frame until its pose_with_covariance (sent whether or not the gate passes it) comes."""
    for _ in range(10):
        graph.image_pub.publish(image_message(frame, stamp_ns))
        if wait_until(lambda: any(m.header.stamp.nanosec == stamp_ns % 10**9 for m in with_cov), 2.0):
            return
    raise AssertionError(f"no answer to the frame stamped {stamp_ns}")


def test_relocalize_sends_exactly_one_seed_from_a_confident_frame(uncertain_model, by_confidence):
    order, sigmas = by_confidence
    graph, node = start(uncertain_model, initialpose_topic="/initialpose", relocalize_timeout=20.0,
                        initialpose_max_position_sigma=between(sigmas), initialpose_max_orientation_sigma=10.0)
    try:
        graph.wait_for_subscriber()
        seeds = subscribe(graph, PoseWithCovarianceStamped, "/initialpose", LATCHED)
        with_cov = subscribe(graph, PoseWithCovarianceStamped, "/pose_with_covariance", 10)
        send(graph, with_cov, FRAMES[order[1]], 30_000_000_001)  # the start-up seed
        assert wait_until(lambda: len(seeds) == 1)
        client = graph.node.create_client(Trigger, "/relocalize")
        assert client.wait_for_service(timeout_sec=20.0)
        answer = client.call_async(Trigger.Request())
        time.sleep(0.5)
        send(graph, with_cov, FRAMES[order[0]], 30_000_000_002)  # too unsure: no seed, no answer yet
        time.sleep(0.3)
        assert len(seeds) == 1 and not answer.done()
        send(graph, with_cov, FRAMES[order[2]], 30_000_000_003)
        assert wait_until(answer.done)
        send(graph, with_cov, FRAMES[order[1]], 30_000_000_004)  # confident, but the call was answered
        time.sleep(0.5)
        assert [s.header.stamp.nanosec for s in seeds] == [1, 3]
        response = answer.result()
        assert response.success and f"x-y sigma {sigmas[2]:.3f} m" in response.message
    finally:
        node.close()
        graph.close()


def test_relocalize_times_out_with_the_reason(uncertain_model, by_confidence):
    order, sigmas = by_confidence
    graph, node = start(uncertain_model, initialpose_topic="/initialpose", relocalize_timeout=0.5,
                        initialpose_max_position_sigma=sigmas[2] / 2, initialpose_max_orientation_sigma=10.0)
    try:
        graph.wait_for_subscriber()
        quiet = call(graph, Trigger, "/relocalize", Trigger.Request())
        assert not quiet.success and quiet.message == "no seed within 0.5 s: no frame with a calibrated sigma arrived"
        with_cov = subscribe(graph, PoseWithCovarianceStamped, "/pose_with_covariance", 10)
        client = graph.node.create_client(Trigger, "/relocalize")
        assert client.wait_for_service(timeout_sec=20.0)
        answer = client.call_async(Trigger.Request())
        send(graph, with_cov, FRAMES[order[2]], 31_000_000_001)  # the most confident frame, still above the limit
        assert wait_until(answer.done)
        unsure = answer.result()
        assert not unsure.success and "1 frame(s) arrived" in unsure.message
        assert f"x-y sigma {sigmas[2]:.3f} m" in unsure.message
    finally:
        node.close()
        graph.close()


def test_the_managed_node_offers_relocalize_only_while_active(uncertain_model):
    graph, node = start(uncertain_model, ManagedLocalizer, initialpose_topic="/initialpose", relocalize_timeout=20.0)

    def step(transition_id):
        request = ChangeState.Request()
        request.transition.id = transition_id
        assert call(graph, ChangeState, "/managed_localizer/change_state", request).success

    def offered():
        return "/relocalize" in {n for n, _ in graph.node.get_service_names_and_types_by_node("managed_localizer", "/")}

    try:
        step(Transition.TRANSITION_CONFIGURE)
        time.sleep(1.0)
        assert not offered()
        step(Transition.TRANSITION_ACTIVATE)
        assert wait_until(offered)
        client = graph.node.create_client(Trigger, "/relocalize")
        assert client.wait_for_service(timeout_sec=20.0)
        waiting = client.call_async(Trigger.Request())  # no frame comes: it waits ...
        time.sleep(0.5)
        started = time.monotonic()
        step(Transition.TRANSITION_DEACTIVATE)  # ... until the node stops answering frames
        assert wait_until(waiting.done, 5.0) and time.monotonic() - started < 5.0
        assert not waiting.result().success and "stopped answering frames" in waiting.result().message
        assert wait_until(lambda: not offered())
        step(Transition.TRANSITION_ACTIVATE)  # the executor survived the call's end: the node still serves
        assert wait_until(offered)
    finally:
        node.close()
        graph.close()


def test_localized_switches_with_the_stated_hysteresis(uncertain_model, by_confidence):
    order, sigmas = by_confidence
    graph, node = start(uncertain_model, gate_max_position_sigma=between(sigmas), localized_window=3,
                        localized_threshold=2, localized_timeout=0.0)
    try:
        graph.wait_for_subscriber()
        states = subscribe(graph, Bool, "/localized", LATCHED)
        assert wait_until(lambda: [s.data for s in states] == [False])  # latched: a late subscriber gets it
        with_cov = subscribe(graph, PoseWithCovarianceStamped, "/pose_with_covariance", 10)
        good, bad = FRAMES[order[1]], FRAMES[order[0]]
        expected = [False, False, True, True, False, False, True]  # after each frame below
        for i, frame in enumerate([bad, good, good, bad, bad, good, good]):
            send(graph, with_cov, frame, 32_000_000_000 + i)
            assert node.logic.state.localized is expected[i], i
        time.sleep(0.5)
        assert [s.data for s in states] == [False, True, False, True]  # one message per change
    finally:
        node.close()
        graph.close()


def test_a_threshold_of_half_the_window_is_refused(tiny_model):
    graph = Graph()
    try:
        with pytest.raises(StartupError, match="localized_threshold"):
            Localizer(context=graph.context, parameter_overrides=[
                Parameter("model_path", value=str(tiny_model)), Parameter("localized_window", value=4),
                Parameter("localized_threshold", value=2)])
    finally:
        graph.close()


MOUNTING = [0.2, 0.0, 0.5, -0.5, 0.5, -0.5, 0.5]  # a camera ahead of and above the base, looking forward


def odom_base(t_s):
    """Odometry's base pose: a line and a constant turn rate, so interpolation between two stamps is exact."""
    yaw = geometry.quaternion_from_axis_angle(np.array([0.0, 0.0, 1.0]), 0.05 * t_s)
    return np.array([0.3 * t_s, 0.1, 0.0]), yaw


def tf_message(stamp_ns, parent, child, position, quaternion_wxyz):
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    t = TransformStamped()
    t.header.stamp.sec, t.header.stamp.nanosec = divmod(int(stamp_ns), 10**9)
    t.header.frame_id, t.child_frame_id = parent, child
    t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = (float(v) for v in position)
    w, x, y, z = (float(v) for v in quaternion_wxyz)
    t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z, t.transform.rotation.w = x, y, z, w
    return TFMessage(transforms=[t])


def as_pose(transform):
    tr, r = transform.translation, transform.rotation
    return np.array([tr.x, tr.y, tr.z]), np.array([r.w, r.x, r.y, r.z])


@pytest.fixture
def with_odometry(uncertain_model):
    """A localizer broadcasting map -> odom with a gate between the frames (the base pose's sigmas, which the
    lever arm widens), the odometry publisher, and the broadcasts it sends."""
    from tf2_msgs.msg import TFMessage

    order, sigmas = position_sigmas(uncertain_model, MOUNTING)
    graph, node = start(uncertain_model, publish_tf=True, camera_mounting=MOUNTING, tf_publish_rate=20.0,
                        gate_max_position_sigma=between(sigmas), transform_tolerance=0.1)
    odometry = graph.node.create_publisher(TFMessage, "/tf", QoSProfile(depth=100,
                                                                        reliability=ReliabilityPolicy.RELIABLE))
    broadcasts = []
    graph.node.create_subscription(TFMessage, "/tf", lambda m: broadcasts.extend(
        t for t in m.transforms if t.child_frame_id == "odom"), 100)
    graph.wait_for_subscriber()
    assert wait_until(lambda: odometry.get_subscription_count() >= 2)  # the localizer's and our own
    yield graph, node, odometry, broadcasts, order
    node.close()
    graph.close()


def stamp_of(transform):
    return transform.header.stamp.sec * 10**9 + transform.header.stamp.nanosec


def test_map_to_odom_composes_to_the_localized_base_pose_at_the_image_stamp(with_odometry):
    graph, node, odometry, broadcasts, order = with_odometry
    image_s = 40.0
    for t_s in (image_s - 0.05, image_s + 0.05):  # the image stamp lies between two odometry transforms
        odometry.publish(tf_message(t_s * 1e9, "odom", "base_link", *odom_base(t_s)))
    time.sleep(0.5)
    pose = graph.send_and_wait(image_message(FRAMES[order[2]], int(image_s * 1e9)))
    fix_stamp = int(image_s * 1e9) + 100_000_000  # stamped ahead by transform_tolerance
    assert wait_until(lambda: any(stamp_of(t) == fix_stamp for t in broadcasts))
    fix = next(t for t in broadcasts if stamp_of(t) == fix_stamp)
    assert fix.header.frame_id == "map"
    map_base = geometry.pose_compose(as_pose(fix.transform), odom_base(image_s))
    p, o = pose.pose.position, pose.pose.orientation
    assert np.linalg.norm(map_base[0] - [p.x, p.y, p.z]) < 1e-3
    assert geometry.orientation_error_deg(map_base[1][None], np.array([[o.w, o.x, o.y, o.z]]))[0] < 0.01
    wrong = geometry.pose_compose(as_pose(fix.transform), odom_base(image_s + 0.05))  # the nearest, not interpolated
    assert np.linalg.norm(wrong[0] - [p.x, p.y, p.z]) > 1e-3

    # held and re-stamped between fixes: later stamps, the same transform
    count = len(broadcasts)
    assert wait_until(lambda: len(broadcasts) >= count + 3)
    later = broadcasts[count:count + 3]
    assert all(stamp_of(a) < stamp_of(b) for a, b in zip(later, later[1:]))
    assert all(np.allclose(np.concatenate(as_pose(t.transform)), np.concatenate(as_pose(fix.transform)))
               for t in later)


def test_a_gated_frame_leaves_map_to_odom_unchanged(with_odometry):
    graph, node, odometry, broadcasts, order = with_odometry
    for t_s in (49.9, 50.1, 59.9, 60.1):
        odometry.publish(tf_message(t_s * 1e9, "odom", "base_link", *odom_base(t_s)))
    time.sleep(0.5)
    graph.send_and_wait(image_message(FRAMES[order[2]], 50 * 10**9))
    assert wait_until(lambda: any(stamp_of(t) == 50 * 10**9 + 100_000_000 for t in broadcasts))
    held = np.concatenate(as_pose(broadcasts[-1].transform))
    with_cov = subscribe(graph, PoseWithCovarianceStamped, "/pose_with_covariance", 10)
    send(graph, with_cov, FRAMES[order[0]], 60 * 10**9)  # above the gate
    count = len(broadcasts)
    assert wait_until(lambda: len(broadcasts) >= count + 3)
    assert not any(stamp_of(t) == 60 * 10**9 + 100_000_000 for t in broadcasts)
    assert all(np.allclose(np.concatenate(as_pose(t.transform)), held) for t in broadcasts[count:])


def test_publish_tf_needs_a_mounting(tiny_model):
    graph = Graph()
    try:
        with pytest.raises(StartupError, match="publish_tf .* camera_mounting or mounting_from_tf"):
            Localizer(context=graph.context, parameter_overrides=[
                Parameter("model_path", value=str(tiny_model)), Parameter("publish_tf", value=True)])
    finally:
        graph.close()
