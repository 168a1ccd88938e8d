"""The managed (lifecycle) localizer driven by lifecycle_msgs ChangeState calls from another node."""
import threading
import time

import numpy as np
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.parameter import Parameter

from eposenet_ros.managed_localizer import ManagedLocalizer
from ros_harness import Graph, call, image_message, wait_until

PICTURE = np.random.default_rng(5).integers(0, 256, size=(40, 48, 3), dtype=np.uint8)


def transition(graph, transition_id):
    request = ChangeState.Request()
    request.transition.id = transition_id
    return call(graph, ChangeState, "/managed_localizer/change_state", request).success


def state(graph):
    return call(graph, GetState, "/managed_localizer/get_state", GetState.Request()).current_state.id


def unanswered(graph, stamp_ns, wait=1.5):
    """Publish a frame a few times; True when no pose answered it."""
    for _ in range(3):
        graph.image_pub.publish(image_message(PICTURE, stamp_ns))
        time.sleep(wait / 3)
    return not any(p.header.stamp.sec * 10**9 + p.header.stamp.nanosec == stamp_ns for p in graph.poses)


def seeding_node(model):
    """A graph with a managed localizer that seeds /initialpose from any frame, and the seeds it receives."""
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    graph = Graph()
    node = graph.add(ManagedLocalizer(context=graph.context, parameter_overrides=[
        Parameter("model_path", value=str(model)), Parameter("initialpose_topic", value="/initialpose"),
        Parameter("initialpose_max_position_sigma", value=1e6),
        Parameter("initialpose_max_orientation_sigma", value=10.0)]))
    seeds = []
    graph.node.create_subscription(PoseWithCovarianceStamped, "/initialpose", seeds.append, QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    return graph, node, seeds


def test_frames_are_answered_only_while_active(tiny_model, tmp_path):
    graph = Graph()
    node = graph.add(ManagedLocalizer(context=graph.context, parameter_overrides=[
        Parameter("model_path", value=str(tiny_model)), Parameter("diagnostics_period", value=0.2)]))
    try:
        assert state(graph) == State.PRIMARY_STATE_UNCONFIGURED
        assert node.logic is None  # nothing is loaded before configure
        assert transition(graph, Transition.TRANSITION_CONFIGURE)
        assert state(graph) == State.PRIMARY_STATE_INACTIVE
        assert node.logic.estimator is not None
        graph.wait_for_subscriber()
        assert unanswered(graph, 30_000_000_001)
        # the publishers are up whenever frames are answered: activated before, deactivated after
        switches, set_accepting = [], node.logic.set_accepting
        node.logic.set_accepting = lambda on: (switches.append((on, node.logic.pose_pub.is_activated)),
                                               set_accepting(on))

        assert transition(graph, Transition.TRANSITION_ACTIVATE)
        assert state(graph) == State.PRIMARY_STATE_ACTIVE
        pose = graph.send_and_wait(image_message(PICTURE, 30_000_000_002))
        assert pose.header.frame_id == "map"

        assert transition(graph, Transition.TRANSITION_DEACTIVATE)
        assert unanswered(graph, 30_000_000_003)
        assert switches == [(True, True), (False, True)]

        assert transition(graph, Transition.TRANSITION_CLEANUP)
        assert state(graph) == State.PRIMARY_STATE_UNCONFIGURED
        assert node.logic is None  # cleanup released the model
        assert wait_until(lambda: graph.image_pub.get_subscription_count() == 0)

        # configure again after cleanup: the same node localizes again
        assert transition(graph, Transition.TRANSITION_CONFIGURE)
        assert transition(graph, Transition.TRANSITION_ACTIVATE)
        graph.wait_for_subscriber()
        graph.send_and_wait(image_message(PICTURE, 30_000_000_004))
    finally:
        node.close()
        graph.close()


def test_a_failed_configure_leaves_the_node_unconfigured_and_holds_nothing(tiny_model, tmp_path):
    graph = Graph()
    missing = graph.add(ManagedLocalizer(context=graph.context, parameter_overrides=[
        Parameter("model_path", value=str(tmp_path / "missing.onnx"))]))
    try:
        assert not transition(graph, Transition.TRANSITION_CONFIGURE)
        assert state(graph) == State.PRIMARY_STATE_UNCONFIGURED
        assert graph.image_pub.get_subscription_count() == 0
    finally:
        missing.close()
    # this one fails after its model loaded (a seed needs a model with uncertainty): nothing stays
    late = graph.add(ManagedLocalizer(context=graph.context, parameter_overrides=[
        Parameter("model_path", value=str(tiny_model)), Parameter("initialpose_topic", value="/initialpose")]))
    try:
        assert not transition(graph, Transition.TRANSITION_CONFIGURE)
        assert state(graph) == State.PRIMARY_STATE_UNCONFIGURED
        assert late.logic is None and not late.get_publisher_names_and_types_by_node(
            "managed_localizer", "/").count(("/pose", ["geometry_msgs/msg/PoseStamped"]))
    finally:
        late.close()
        graph.close()


def test_an_inactive_node_handles_no_frame_and_keeps_its_seed_for_the_active_one(uncertain_model):
    """The lifecycle publisher would drop an inactive node's poses anyway; the node itself must not localize
    (its counters stay at zero) nor spend the one-shot seed on frames it was not asked to answer."""
    graph, node, seeds = seeding_node(uncertain_model)
    try:
        assert transition(graph, Transition.TRANSITION_CONFIGURE)
        graph.wait_for_subscriber()
        assert unanswered(graph, 31_000_000_001)
        assert node.logic.stats.received == 0 and node.logic.stats.processed == 0 and not node.logic.seed.sent
        assert transition(graph, Transition.TRANSITION_ACTIVATE)
        graph.send_and_wait(image_message(PICTURE, 31_000_000_002))
        # the seed goes out before the frame is counted (eposenet_ros/localizer.py): wait for both
        assert wait_until(lambda: len(seeds) == 1 and node.logic.stats.processed == 1)
        assert seeds[0].header.stamp.nanosec == 2
    finally:
        node.close()
        graph.close()


def test_a_node_deactivated_while_it_publishes_a_frame_sends_that_frames_seed_first(uncertain_model):
    """Deactivation waits for the frame being published: the seed that frame takes goes out while the
    publishers are up, instead of being spent on a lifecycle publisher already down and never sent."""
    graph, node, seeds = seeding_node(uncertain_model)
    entered, release = threading.Event(), threading.Event()

    class HeldGate:
        """The node's gate, holding the frame after the node checked it is active and before the seed."""

        def __init__(self, gate):
            self.gate, self.enabled = gate, gate.enabled

        def passes(self, sigma):
            entered.set()
            release.wait(20.0)
            return self.gate.passes(sigma)

    try:
        assert transition(graph, Transition.TRANSITION_CONFIGURE)
        assert transition(graph, Transition.TRANSITION_ACTIVATE)
        graph.wait_for_subscriber()
        node.logic.gate = HeldGate(node.logic.gate)
        for _ in range(20):  # a best-effort subscription may miss the first frames after discovery
            graph.image_pub.publish(image_message(PICTURE, 32_000_000_001))
            if entered.wait(1.0):
                break
        assert entered.is_set()
        deactivated = []
        deactivating = threading.Thread(target=lambda: deactivated.append(
            transition(graph, Transition.TRANSITION_DEACTIVATE)))
        deactivating.start()
        time.sleep(0.5)  # the deactivation is under way while the frame is held
        release.set()
        deactivating.join(30.0)
        assert deactivated == [True]
        assert wait_until(lambda: len(seeds) == 1, timeout=5.0)
        assert (seeds[0].header.stamp.sec, seeds[0].header.stamp.nanosec) == (32, 1)
    finally:
        release.set()
        node.close()
        graph.close()
