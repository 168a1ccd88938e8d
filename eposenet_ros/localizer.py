"""The ``localizer`` node: sensor_msgs/Image in, geometry_msgs/PoseStamped out, one pose per frame.

:class:`LocalizerLogic` is the work both flavours share, an object each node owns (its
``logic``); :class:`Localizer` is the plain node and :mod:`eposenet_ros.managed_localizer`
the lifecycle one.

Subscriptions only hand the newest frame to a worker thread (see
:mod:`eposenet_ros.frame_slot`), so the node never falls behind the camera;
decoding, preprocessing and inference happen on the worker with the shared
:class:`~eposenet_ros.pose_estimator.PoseEstimator`.
"""
from __future__ import annotations

import sys
import threading
import time
from typing import Any, Callable, Dict, List, Optional

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from eposenet_core.data.tf_tree import TfError
from eposenet_core.runtime.intrinsics import CameraIntrinsics
from eposenet_core.runtime.vocabulary import CheckpointError
from eposenet_core.runtime.loader import describe_model
from eposenet_core.runtime.mounting import Mounting
from eposenet_core.runtime.uncertainty import covariance_6x6

from .confidence_gate import ConfidenceGate, fused_sigma
from .frame_slot import LatestFrameSlot
from .frame_transport import large_frame_warning
from .initial_pose_seed import InitialPoseSeed
from .localization_state import LocalizationState
from .map_odom import MapOdom
from .localizer_parameters import DEFAULTS, LocalizerSettings, StartupError, declare_parameters, read_settings
from .localizer_stats import LocalizerStats
from .pose_estimator import PoseEstimate, PoseEstimator, RejectedFrame
from .published_covariance import PublishedCovariance
from .pose_messages import pose_messages
from .tf_broadcast import TfBroadcast
from .tf_mounting import TfMounting

NODE_NAME = "localizer"
INTERNAL_ERROR = "internal_error"
WARN_THROTTLE_S = 5.0
WORKER_JOIN_S = 30.0  # longest a stop waits for the frame being localized
# after a relocalize call's callback returns, the executor still sends its answer: the service is destroyed
# only this long after the last call returned (rclpy raises out of spin when an answer meets a destroyed one)
ANSWER_GRACE_S = 0.2


class LocalizerLogic:
    """What both node flavours do between the camera and the pose topics, as an object its node owns.

    Building one loads the model and opens the node's topics; :meth:`close` closes them and
    releases the model. The plain node holds one for its whole life, the managed one from
    configure to cleanup. ``make_publisher`` / ``destroy_publisher`` are the node's own
    (lifecycle publishers for the managed node).
    """

    def __init__(self, node: Node, settings: LocalizerSettings, make_publisher: Callable,
                 destroy_publisher: Callable, accepting: bool = True):
        """Load the model and open the topics; frames are localized while ``accepting`` is true.

        Everything opened is recorded as it is opened, so a start that fails half-way closes what it
        opened before it raises (a managed node's configure that fails keeps nothing).
        """
        self.node = node
        self._publishing = threading.Lock()
        self.accepting = False  # until the start below, when ``accepting``
        self.slot: Optional[LatestFrameSlot] = None
        self.relocalize_service: Any = None
        self._calls = threading.Condition()  # relocalize calls in flight, which a stop waits for
        self._calls_in_flight = 0
        self._closers: List[Callable[[], None]] = []
        try:
            self._open(settings, make_publisher, destroy_publisher)
            if accepting:
                self._start_answering()
        except BaseException:
            self.close()
            raise

    def _open(self, p: LocalizerSettings, make_publisher: Callable, destroy_publisher: Callable) -> None:
        try:
            self.estimator = PoseEstimator(p["model_path"], p["device"], p["max_image_pixels"],
                                           p["allow_torchscript"], p["num_threads"], p["refine_pose"], p.geometric)
        except (CheckpointError, ValueError, OSError) as exc:
            raise StartupError(f"cannot load model_path '{p['model_path']}': {exc}") from exc
        except ImportError as exc:  # a checkpoint on a robot without torch
            raise StartupError(f"cannot load model_path '{p['model_path']}': {exc}; export an ONNX file, which "
                               "onnxruntime runs without torch") from exc
        self._closers.append(lambda: setattr(self, "estimator", None))
        meta = self.estimator.model.metadata
        self.frame_id = p["frame_id"]
        self.mounting = p.mounting
        self.base_frame = p.base_frame
        self.covariance = p.covariance
        self.tf_mounting: Optional[TfMounting] = None
        if p["mounting_from_tf"]:
            self.tf_mounting = TfMounting(self.node, self.base_frame)
            self._closers.append(self.tf_mounting.close)
        self.seed: Optional[InitialPoseSeed] = None
        if p["initialpose_topic"]:
            if not meta.get("uncertainty"):
                raise StartupError("initialpose_topic needs a model trained with --uncertainty: a fixed covariance "
                                   "says nothing about which frame is good enough to seed from")
            self.seed = InitialPoseSeed(p["initialpose_max_position_sigma"], p["initialpose_max_orientation_sigma"])
            if self.mounting is None and self.tf_mounting is None:
                self.node.get_logger().warning(
                    f"{p['initialpose_topic']} will be seeded with the camera's optical-frame pose: AMCL reads it "
                    "as the robot base's; give camera_mounting or mounting_from_tf (docs/node.md, 'Mounting')")
        self.relocalize_timeout = p["relocalize_timeout"]
        self.state = LocalizationState(p["localized_window"], p["localized_threshold"], p["localized_timeout"])
        self.published = PublishedCovariance(p["covariance"], self.estimator.covariance_fits(), p["rejection_level"])
        if self.published.fits:
            log = self.node.get_logger().warning if self.published.unfitted else self.node.get_logger().info
            log(self.published.describe())
        self.gate = ConfidenceGate(p["gate_max_position_sigma"], p["gate_max_orientation_sigma"])
        self.gate_dimensions = p["gate_dimensions"]
        if self.gate.enabled and not meta.get("uncertainty"):
            raise StartupError("gate_max_position_sigma / gate_max_orientation_sigma need a model trained with "
                               "--uncertainty: a fixed covariance cannot tell a lost frame from a good one")

        def publisher(*args: Any) -> Any:
            pub = make_publisher(*args)
            self._closers.append(lambda: destroy_publisher(pub))
            return pub

        self.tf: Optional[TfBroadcast] = None
        if p["publish_tf"]:
            if self.mounting is None and self.tf_mounting is None:
                raise StartupError("publish_tf broadcasts map -> odom from the robot base's pose: give "
                                   "camera_mounting or mounting_from_tf (docs/node.md, 'map -> odom')")
            self.tf = TfBroadcast(self.node, self.frame_id, MapOdom(p["odom_frame"], self.base_frame,
                                                                    p["tf_smoothing"], p["transform_tolerance"]),
                                  p["transform_tolerance"], p["tf_publish_rate"], make_publisher, destroy_publisher,
                                  lambda: self.accepting)
            self._closers.append(self.tf.close)

        image_qos = qos_profile_sensor_data if p["image_qos"] == "sensor_data" else \
            QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        self.best_effort = image_qos.reliability == ReliabilityPolicy.BEST_EFFORT
        self.rmw = rclpy.get_rmw_implementation_identifier()
        out_qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pose_pub = publisher(PoseStamped, "pose", out_qos)
        self.pose_cov_pub = publisher(PoseWithCovarianceStamped, "pose_with_covariance", out_qos)
        self.diag_pub = publisher(DiagnosticArray, "/diagnostics", out_qos)
        # transient local: a subscriber with that durability that joins later still gets the seed
        self.seed_pub = None if self.seed is None else publisher(
            PoseWithCovarianceStamped, p["initialpose_topic"],
            QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        # latched as well: a behaviour tree that starts later still learns the current state
        self.localized_pub = publisher(Bool, "localized", QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.stats = LocalizerStats()
        self._last_warning: Dict[str, float] = {}
        raw = self.node.create_subscription(Image, "image", lambda m: self._on_frame(m, False), image_qos)
        self._closers.append(lambda: self.node.destroy_subscription(raw))
        # image_transport's convention: the compressed stream is <image topic>/compressed, after remapping
        self.compressed_topic = self.node.resolve_topic_name("image") + "/compressed"
        compressed = self.node.create_subscription(CompressedImage, self.compressed_topic,
                                                   lambda m: self._on_frame(m, True), image_qos)
        self._closers.append(lambda: self.node.destroy_subscription(compressed))
        if self.estimator.refiner is not None:
            # image_transport's convention: camera_info lies beside the image topic
            info_topic = self.node.resolve_topic_name("image").rsplit("/", 1)[0] + "/camera_info"
            info = self.node.create_subscription(CameraInfo, info_topic, self._on_camera_info, image_qos)
            self._closers.append(lambda: self.node.destroy_subscription(info))
        self.diagnostics_period = p["diagnostics_period"]
        timer = self.node.create_timer(self.diagnostics_period, self._publish_diagnostics)
        self._closers.append(lambda: self.node.destroy_timer(timer))
        # the worker gets its own slot and estimator: a later start cannot hand them to an old worker
        slot = LatestFrameSlot()
        worker = threading.Thread(target=self._work, args=(slot, self.estimator), name="eposenet-inference",
                                  daemon=True)
        worker.start()
        self.slot = slot
        self._closers.append(lambda: self._stop_worker(slot, worker))
        retrieval = getattr(self.estimator.model, "retrieval", None)
        self.node.get_logger().info(
            f"localizing with {p['model_path']} ({describe_model(meta)}, "
            f"input {meta.get('input_size')}, device {self.estimator.device}); images on "
            f"{self.node.resolve_topic_name('image')} and {self.compressed_topic}; "
            f"publishing in frame '{self.frame_id}'"
            + (f"; refined by {retrieval.describe()}" if retrieval is not None and p["refine_pose"] else "")
            + (f"; geometric pose from a map of {len(self.estimator.refiner.map)} keyframes, intrinsics from "
               f"{info_topic} (until it speaks: the map's)" if self.estimator.refiner is not None else "")
            + (f"; seeding {p['initialpose_topic']} once and on the relocalize service" if self.seed else ""))

    def _on_camera_info(self, message: CameraInfo) -> None:
        """The camera's intrinsics for the geometric pose (plumb_bob distortion, or none)."""
        if message.distortion_model not in ("plumb_bob", "") or message.k[0] <= 0:
            self._warn("camera_info", f"camera_info ignored: distortion model '{message.distortion_model}' or "
                       "no focal length; the map's intrinsics stay in use")
            return
        try:
            intrinsics = CameraIntrinsics.from_camera_info({"width": message.width, "height": message.height,
                                                            "k": message.k, "d": message.d})
        except ValueError as exc:
            self._warn("camera_info", f"camera_info ignored: {exc}")
            return
        estimator = self.estimator
        if estimator is not None:
            estimator.intrinsics = intrinsics

    def _stop_worker(self, slot: LatestFrameSlot, worker: threading.Thread) -> None:
        self.slot = None
        slot.close()
        worker.join(timeout=WORKER_JOIN_S)
        if worker.is_alive():
            self.node.get_logger().error(f"the inference worker did not finish its frame within "
                                         f"{WORKER_JOIN_S:g} s; it stops after it")

    def set_accepting(self, accepting: bool) -> None:
        """Start or stop answering frames (and offering the relocalize service). It waits for a frame being
        published, so a managed node deactivates between frames and never spends the one-shot seed on a
        publisher already down."""
        if accepting:
            self._start_answering()
            return
        with self._publishing:
            was_accepting, self.accepting = self.accepting, False
            if was_accepting and self.state.reset():  # not answering frames, it localizes nothing
                self._publish_state()
        seed = getattr(self, "seed", None)  # None too when the start failed before the seed was made
        if seed is not None:
            seed.cancel()  # a request still waiting answers now
        if self.relocalize_service is not None:
            with self._calls:
                self._calls.wait_for(lambda: self._calls_in_flight == 0, timeout=WORKER_JOIN_S)
            time.sleep(ANSWER_GRACE_S)
            self.node.destroy_service(self.relocalize_service)
            self.relocalize_service = None

    def _start_answering(self) -> None:
        with self._publishing:
            self.accepting = True
            self.localized_pub.publish(Bool(data=self.state.localized))
        if self.seed is not None and self.relocalize_service is None:
            # its own callback group: the request waits for a frame while the subscriptions keep running;
            # calls are answered one at a time
            self.relocalize_service = self.node.create_service(Trigger, "relocalize", self._on_relocalize,
                                                               callback_group=MutuallyExclusiveCallbackGroup())

    def _on_relocalize(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Arm the seed and answer once a frame was sent to initialpose_topic, or the timeout passed."""
        with self._calls:
            self._calls_in_flight += 1
        try:
            return self._relocalize(response)
        finally:
            with self._calls:
                self._calls_in_flight -= 1
                self._calls.notify_all()

    def _relocalize(self, response: Trigger.Response) -> Trigger.Response:
        seed = self.seed
        armed = seed.arm()
        armed.wait(self.relocalize_timeout)
        sigma = seed.cancel(armed)  # a frame taken just as the wait ended still counts
        if sigma is not None:
            response.success = True
            response.message = (f"seeded {self.seed_pub.topic_name}: x-y sigma {sigma[0]:.3f} m, "
                                f"yaw sigma {np.degrees(sigma[1]):.2f} deg")
        else:
            why = "the node stopped answering frames" if not self.accepting else seed.why_not()
            response.success = False
            response.message = f"no seed within {self.relocalize_timeout:g} s: {why}"
        self.node.get_logger().info(f"relocalize: {response.message}")
        return response

    def close(self) -> None:
        """Stop the worker, close the topics and release the model, newest first (safe to call twice)."""
        self.set_accepting(False)
        closers, self._closers = self._closers, []
        for close in reversed(closers):
            close()

    # -- subscription side: hand over and return -------------------------------------------------
    def _on_frame(self, message: Any, compressed: bool) -> None:
        slot = self.slot
        if slot is None or not self.accepting:  # a managed node that is not active answers no frames
            return
        self.stats.frame_received()
        if not compressed:
            warning = large_frame_warning(len(message.data), self.best_effort, self.rmw)
            if warning:
                self._warn("large_frame", warning)
        slot.put((message, compressed), time.monotonic())

    # -- worker side -----------------------------------------------------------------------------
    def _work(self, slot: LatestFrameSlot, estimator: PoseEstimator) -> None:
        while not slot.closed:
            item = slot.take(timeout=0.5)
            if item is None:
                continue
            (message, compressed), _ = item
            try:
                estimate = estimator.estimate_message(message, compressed)
                self._publish(message.header, estimate)
            except RejectedFrame as exc:
                self.stats.frame_rejected(exc.reason)
                self._warn(exc.reason, f"frame rejected ({exc.reason}): {exc}")
            except Exception as exc:  # noqa: BLE001 - one frame, whatever went wrong, must not end the worker
                self.stats.frame_rejected(INTERNAL_ERROR)
                self._warn(INTERNAL_ERROR, f"frame rejected ({INTERNAL_ERROR}): {type(exc).__name__}: "
                           f"{str(exc).splitlines()[0][:300] if str(exc) else ''}")

    def _publish(self, header: Any, estimate: PoseEstimate) -> None:
        with self._publishing:  # set_accepting waits for this frame, so its pose and seed meet live publishers
            if not self.accepting:  # deactivated while this frame was in flight: its pose (and seed) would be lost
                return
            position, quaternion = estimate.position, estimate.quaternion
            # a model trained with --uncertainty gives each frame its own calibrated covariance
            covariance = self.covariance if estimate.sigma is None else covariance_6x6(
                self.published.sigma(estimate.sigma, estimate.source))
            # the gate's and the seed's limits are stated on the calibrated (95%-quantile) sigma
            stated = None if estimate.sigma is None else covariance_6x6(estimate.sigma)
            mounting = self.mounting if self.tf_mounting is None else self.tf_mounting.mounting_for(header.frame_id)
            if mounting is not None:
                covariance = mounting.base_covariance(covariance, quaternion)
                stated = None if stated is None else mounting.base_covariance(stated, quaternion)
                position, quaternion = mounting.base_pose(position, quaternion)
            pose, with_cov = pose_messages(header.stamp, self.frame_id, position, quaternion, covariance)
            confident = self.gate.passes(None if stated is None else fused_sigma(stated, self.gate_dimensions))
            stamp_ns = header.stamp.sec * 1_000_000_000 + header.stamp.nanosec
            if confident and self.tf is not None:
                try:
                    self.tf.fix(stamp_ns, position, quaternion)
                except TfError as exc:
                    self.stats.frame_without_odometry()
                    self._warn("no_odometry", f"map -> odom not updated: {exc}")
            if self.state.update(confident, time.monotonic()):  # first: a pose's receiver sees the state it made
                self._publish_state()
            if confident:
                self.pose_pub.publish(pose)
            else:
                self.stats.frame_gated()
            self.pose_cov_pub.publish(with_cov)
            planar = None if self.seed is None or stated is None else fused_sigma(stated, "planar")  # AMCL's x, y, yaw
            if self.seed is not None and self.seed.take(planar, gated=not confident):
                self.seed_pub.publish(self._seed_message(header.stamp, estimate, mounting))
                self.node.get_logger().info(f"seeded {self.seed_pub.topic_name}: x-y sigma {planar[0]:.3f} m, "
                                            f"yaw sigma {np.degrees(planar[1]):.2f} deg")
            latency = (self.node.get_clock().now().nanoseconds - stamp_ns) / 1e9
            if estimate.fallback_detail:
                self._warn(estimate.fallback, "the geometric pose failed, the refined pose was published: "
                           f"{estimate.fallback_detail}")
            self.stats.frame_processed(estimate.inference_s, latency, estimate.source, estimate.fallback or "")

    def _seed_message(self, stamp: Any, estimate: PoseEstimate, mounting: Optional[Mounting]) -> Any:
        """The seed of a frame with a sigma: its published pose with the seed's wider covariance."""
        covariance = covariance_6x6(self.published.seed_sigma(estimate.sigma, estimate.source))
        position, quaternion = estimate.position, estimate.quaternion
        if mounting is not None:
            covariance = mounting.base_covariance(covariance, quaternion)
            position, quaternion = mounting.base_pose(position, quaternion)
        return pose_messages(stamp, self.frame_id, position, quaternion, covariance)[1]

    def _publish_state(self) -> None:
        self.localized_pub.publish(Bool(data=self.state.localized))
        self.node.get_logger().info(self.state.describe())

    def _warn(self, reason: str, text: str) -> None:
        now = time.monotonic()
        if now - self._last_warning.get(reason, -1e9) >= WARN_THROTTLE_S:
            self._last_warning[reason] = now
            self.node.get_logger().warning(text)

    def _publish_diagnostics(self) -> None:
        slot = self.slot
        if slot is None or not self.accepting:  # an inactive managed node's publishers are down
            return
        with self._publishing:
            if self.state.check_timeout(time.monotonic()):
                self._publish_state()
        values = self.stats.report(slot.dropped) + [("localized", str(self.state.localized).lower())] + [
            (name, f"{value:.3f}") for name, value in self.published.thresholds().items()]
        status = DiagnosticStatus(name=f"{self.node.get_fully_qualified_name()}: localization",
                                  hardware_id="eposenet")
        recent, lost = self.stats.trouble_since_last_report()
        status.level = DiagnosticStatus.WARN if recent or lost or not self.state.localized else DiagnosticStatus.OK
        trouble = [f"{recent} frames rejected"] * bool(recent) + [f"lost: {lost} frames above the gate"] * bool(lost)
        status.message = self.state.describe() + (
            f"; {', '.join(trouble)} in the last {self.diagnostics_period:g} s" if trouble else "")
        status.values = [KeyValue(key=k, value=v) for k, v in values]
        array = DiagnosticArray()
        array.header.stamp = self.node.get_clock().now().to_msg()
        array.status = [status]
        self.diag_pub.publish(array)


class Localizer(Node):
    """E-PoseNet camera relocalization node: localizes from start-up until it is closed."""

    def __init__(self, **kwargs: Any):
        super().__init__(NODE_NAME, **kwargs)
        declare_parameters(self)
        self.logic: Optional[LocalizerLogic] = LocalizerLogic(self, read_settings(self), self.create_publisher,
                                                              self.destroy_publisher)

    def close(self) -> None:
        """Stop the worker, close the topics and destroy the node."""
        if self.logic is not None:
            self.logic.close()
            self.logic = None
        self.destroy_node()


USAGE = """usage: {name} [--help] --ros-args -p model_path:=MODEL [-p NAME:=VALUE ...] [--params-file FILE]
                 [-r image:=TOPIC]

E-PoseNet camera relocalization node{managed}: subscribes image (sensor_msgs/Image) and image/compressed,
publishes pose (PoseStamped), pose_with_covariance, localized (std_msgs/Bool) and /diagnostics; with
initialpose_topic, offers the relocalize service (std_srvs/Trigger).
Parameters (defaults in config/localizer.yaml): """ + ", ".join(DEFAULTS) + "\n"


def run_node(make_node: Callable[[], Any], name: str, args: Optional[List[str]] = None, managed: str = "") -> int:
    """Spin the node ``make_node`` builds until SIGINT/SIGTERM (exit 0); start-up errors exit 1 with one line."""
    argv = list(args if args is not None else sys.argv)
    own = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    if "-h" in own or "--help" in own:
        print(USAGE.format(name=name, managed=managed), end="")
        return 0
    rclpy.init(args=argv)
    node = None
    try:
        node = make_node()
        # two threads: a relocalize request waits for its frame while the subscriptions and timers run
        rclpy.spin(node, executor=MultiThreadedExecutor(num_threads=2))
    except StartupError as exc:
        print(f"[{name}] error: {exc}", file=sys.stderr)
        return 1
    except rclpy.exceptions.ParameterException as exc:
        print(f"[{name}] error: bad parameter: {exc}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.close()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run eposenet_ros localizer``."""
    return run_node(Localizer, NODE_NAME, args)


if __name__ == "__main__":
    raise SystemExit(main())
