"""The localizer's parameters: declarations with descriptions, and their checked values.

Every parameter is read-only: both node flavours (plain and managed) take
their settings once, at start-up or at the lifecycle's configure transition.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, Optional

import numpy as np
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidTopicNameException
from rclpy.node import Node
from rclpy.validate_topic_name import validate_topic_name

from eposenet_core.runtime.devices import DEVICE_HELP, parse_device
from eposenet_core.runtime.geometric_pose import GeometricSettings
from eposenet_core.runtime.mounting import Mounting
from eposenet_core.runtime.uncertainty import COVARIANCES, REJECTION_LEVELS

from .confidence_gate import GATE_DIMENSIONS

DEFAULTS: Dict[str, Any] = {
    "model_path": "",
    "allow_torchscript": False,
    "device": "cpu",
    "frame_id": "map",
    "image_qos": "sensor_data",
    "max_image_pixels": 4096 * 4096,
    "num_threads": 0,
    "refine_pose": True,
    "geometric_refinement": True,
    "geometric_candidates": 5,
    "geometric_lookup_candidates": 5,
    "geometric_min_inliers": 30,
    "geometric_reprojection_px": 8.0,
    "position_variance": 0.25,
    "orientation_variance": 0.03,
    "covariance": "variance",
    "rejection_level": 0.95,
    "diagnostics_period": 1.0,
    "camera_mounting": [],
    "mounting_from_tf": False,
    "base_frame": "",
    "initialpose_topic": "",
    "initialpose_max_position_sigma": 0.5,
    "initialpose_max_orientation_sigma": 0.2,
    "gate_max_position_sigma": 0.0,
    "gate_max_orientation_sigma": 0.0,
    "gate_dimensions": "pose",
    "relocalize_timeout": 10.0,
    "localized_window": 10,
    "localized_threshold": 7,
    "localized_timeout": 2.0,
    "publish_tf": False,
    "odom_frame": "odom",
    "transform_tolerance": 0.1,
    "tf_publish_rate": 10.0,
    "tf_smoothing": 0.0,
}
FLOAT_PARAMETERS = {"position_variance": (1e-9, 1e6), "orientation_variance": (1e-9, 1e3),
                    "diagnostics_period": (0.05, 60.0), "initialpose_max_position_sigma": (1e-6, 1e6),
                    "initialpose_max_orientation_sigma": (1e-6, 10.0), "gate_max_position_sigma": (0.0, 1e6),
                    "gate_max_orientation_sigma": (0.0, 10.0), "relocalize_timeout": (0.01, 600.0),
                    "localized_timeout": (0.0, 3600.0), "transform_tolerance": (0.0, 60.0),
                    "tf_publish_rate": (0.1, 1000.0), "tf_smoothing": (0.0, 0.99),
                    "geometric_reprojection_px": (0.1, 100.0), "rejection_level": (0.9, 0.99)}


class StartupError(RuntimeError):
    """A problem that stops the node before it runs: a bad parameter or an unusable model."""


def _descriptor(description: str, integer: Optional[tuple] = None, number: bool = False) -> ParameterDescriptor:
    """A read-only parameter. A ``number`` accepts integer literals too (``-p diagnostics_period:=2``);
    its range is checked by :func:`_float_parameter`."""
    d = ParameterDescriptor(description=description, read_only=True, dynamic_typing=number)
    if integer:
        d.integer_range = [IntegerRange(from_value=integer[0], to_value=integer[1], step=1)]
    return d


DESCRIPTIONS = {
    "model_path": _descriptor("exported ONNX model (eposenet-export) or training checkpoint"),
    "allow_torchscript": _descriptor("also load TorchScript files: they are code that runs when loaded, "
                                     "so only for files you trust"),
    "device": _descriptor(f"inference device: {DEVICE_HELP}"),
    "frame_id": _descriptor("frame_id of the published poses (the map frame)"),
    "image_qos": _descriptor("camera subscription QoS: sensor_data (best effort) or reliable"),
    "max_image_pixels": _descriptor("frames with more pixels are rejected", integer=(1, 2**31 - 1)),
    "num_threads": _descriptor("CPU threads of the inference runtime and, for the node's process, of image "
                               "resizing (OpenCV) and of the retrieval search (numpy's BLAS; faiss past 10,000 "
                               "frames) (0: each library's default, every core)", integer=(0, 256)),
    "refine_pose": _descriptor("answer the retrieval-refined pose when the model file carries retrieval data "
                               "(eposenet-export's default); false: the regressed pose"),
    "geometric_refinement": _descriptor("with a localization map beside the model file (eposenet-export's default), "
                                        "answer the geometric pose (local features and PnP) where it is found, "
                                        "else the refined pose (docs/geometric.md); false: ignore the map"),
    "geometric_candidates": _descriptor("keyframes of the map a frame is matched against, the retrieval's "
                                        "nearest first", integer=(1, 100)),
    "geometric_lookup_candidates": _descriptor("keyframes matched besides, taken in turn with those: the ones "
                                               "whose plain 16x12 thumbnails look most like the frame, blind to "
                                               "exposure (maps of format 2 and later, docs/geometric.md); 0: none",
                                               integer=(0, 100)),
    "geometric_min_inliers": _descriptor("fewest PnP inliers a geometric pose is published with",
                                         integer=(4, 100000)),
    "geometric_reprojection_px": _descriptor("RANSAC inlier threshold [px] for 640-px-wide frames, scaled with "
                                             "the width", number=True),
    "position_variance": _descriptor("diagonal position variance of pose_with_covariance [m^2] for models "
                                     "without per-frame uncertainty", number=True),
    "orientation_variance": _descriptor("diagonal orientation variance of pose_with_covariance [rad^2] for "
                                        "models without per-frame uncertainty", number=True),
    "covariance": _descriptor("what pose_with_covariance carries for a model trained with --uncertainty: "
                              "'variance', the variance-matched covariance an EKF weighs (robot_localization), "
                              "or 'quantile', the one whose 95% ellipse holds 95% of fixes"),
    "rejection_level": _descriptor("share of good fixes the stated rejection thresholds keep (0.9, 0.95 or "
                                   "0.99): logged at start and in /diagnostics as pose0_, position_ and "
                                   "planar_rejection_threshold_*",
                                   number=True),
    "diagnostics_period": _descriptor("seconds between /diagnostics messages", number=True),
    "camera_mounting": _descriptor("camera pose in the base frame [x, y, z, qx, qy, qz, qw]; when set, pose "
                                   "and pose_with_covariance are the base pose ([]: the camera's)", number=True),
    "mounting_from_tf": _descriptor("take the mounting from TF (base_frame -> the image's frame_id) instead; "
                                    "needs tf2_ros, i.e. a system ROS 2 install"),
    "base_frame": _descriptor("name of the robot frame the mounting refers to (default base_link)"),
    "initialpose_topic": _descriptor("publish one PoseWithCovarianceStamped here (e.g. /initialpose for AMCL) "
                                     "once a frame's calibrated uncertainty is below both thresholds ('': off)"),
    "initialpose_max_position_sigma": _descriptor("position standard deviation [m] a frame must be below to "
                                                  "seed initialpose_topic", number=True),
    "initialpose_max_orientation_sigma": _descriptor("orientation standard deviation [rad] a frame must be "
                                                     "below to seed initialpose_topic", number=True),
    "gate_max_position_sigma": _descriptor("frames whose position standard deviation [m] exceeds this are lost: "
                                           "published on pose_with_covariance only, counted in /diagnostics, "
                                           "never a seed (0: off; needs --uncertainty)", number=True),
    "gate_max_orientation_sigma": _descriptor("the same gate on the orientation standard deviation [rad] (0: off)",
                                              number=True),
    "gate_dimensions": _descriptor("what the gate's limits test, on the published (base) pose: 'pose', the "
                                   "largest sigma of any position direction and of any rotation, or 'planar', of "
                                   "any x-y direction and of the yaw (AMCL, two_d_mode)"),
    "relocalize_timeout": _descriptor("seconds the relocalize service waits for a frame to seed "
                                      "initialpose_topic from before it answers failure", number=True),
    "localized_window": _descriptor("frames the localized state is decided on", integer=(1, 1000)),
    "localized_threshold": _descriptor("localized once this many of the last localized_window frames passed the "
                                       "gate, lost once this many failed it (more than half the window)",
                                       integer=(1, 1000)),
    "localized_timeout": _descriptor("seconds without a frame after which the node is no longer localized "
                                     "(0: never)", number=True),
    "publish_tf": _descriptor("broadcast map -> odom on /tf (REP-105) so that map -> base is the localized base "
                              "pose; needs a mounting and odometry's odom -> base on /tf; never beside AMCL, "
                              "which owns that transform"),
    "odom_frame": _descriptor("odometry's frame, the child of the map -> odom broadcast"),
    "transform_tolerance": _descriptor("seconds the broadcast is stamped ahead (as AMCL's), and the most "
                                       "odom -> base may lie from the image stamp", number=True),
    "tf_publish_rate": _descriptor("Hz at which the held map -> odom is re-stamped between fixes", number=True),
    "tf_smoothing": _descriptor("share of the held map -> odom kept at each fix (0: each fix replaces it)",
                                number=True),
}


def _float_parameter(name: str, value: Any, low: float, high: float) -> float:
    """A numeric parameter as float within [low, high], or a StartupError naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise StartupError(f"parameter {name} must be a number, not {value!r}")
    if not low <= float(value) <= high:
        raise StartupError(f"parameter {name} must be within [{low:g}, {high:g}], not {value}")
    return float(value)


def declare_parameters(node: Node) -> None:
    for name, default in DEFAULTS.items():
        node.declare_parameter(name, default, DESCRIPTIONS[name])


@dataclass
class LocalizerSettings:
    """The node's checked parameters."""

    values: Dict[str, Any]
    mounting: Optional[Mounting]
    base_frame: str
    covariance: np.ndarray  # the fallback 6x6 for models without per-frame uncertainty
    geometric: Optional[GeometricSettings]  # None: the map, if any, is ignored

    def __getitem__(self, name: str) -> Any:
        return self.values[name]


def read_settings(node: Node) -> LocalizerSettings:
    """The declared parameters, checked; a StartupError names the first bad one."""
    p = {name: node.get_parameter(name).value for name in DEFAULTS}
    for name, (low, high) in FLOAT_PARAMETERS.items():
        p[name] = _float_parameter(name, p[name], low, high)
    if not p["model_path"]:
        raise StartupError("parameter model_path is required (an exported model.onnx or a training checkpoint)")
    try:
        parse_device(p["device"])
    except ValueError as exc:
        raise StartupError(f"parameter {exc}") from exc
    if p["image_qos"] not in ("sensor_data", "reliable"):
        raise StartupError(f"parameter image_qos must be sensor_data or reliable, not '{p['image_qos']}'")
    if p["covariance"] not in COVARIANCES:
        raise StartupError(f"parameter covariance must be {' or '.join(COVARIANCES)}, not '{p['covariance']}'")
    if p["gate_dimensions"] not in GATE_DIMENSIONS:
        raise StartupError(f"parameter gate_dimensions must be {' or '.join(GATE_DIMENSIONS)}, "
                           f"not '{p['gate_dimensions']}'")
    if p["rejection_level"] not in REJECTION_LEVELS:
        raise StartupError(f"parameter rejection_level must be one of {', '.join(map(str, REJECTION_LEVELS))}, "
                           f"not {p['rejection_level']:g}")
    try:
        mounting = Mounting.from_parameter(p["camera_mounting"])
    except ValueError as exc:
        raise StartupError(str(exc)) from exc
    if mounting is not None and p["mounting_from_tf"]:
        raise StartupError("give camera_mounting or mounting_from_tf, not both")
    if p["initialpose_topic"]:
        try:
            validate_topic_name(p["initialpose_topic"])
        except InvalidTopicNameException as exc:
            raise StartupError(f"parameter initialpose_topic '{p['initialpose_topic']}' is not a topic name: "
                               f"{str(exc).splitlines()[0].rstrip(':')}") from exc
    if not p["localized_window"] >= p["localized_threshold"] > p["localized_window"] / 2:
        raise StartupError(f"parameter localized_threshold ({p['localized_threshold']}) must be more than half "
                           f"localized_window ({p['localized_window']}) and at most all of it")
    uses_base = mounting is not None or p["mounting_from_tf"]
    base_frame = p["base_frame"] or ("base_link" if uses_base else "")
    covariance = np.diag([p["position_variance"]] * 3 + [p["orientation_variance"]] * 3)
    geometric = GeometricSettings(candidates=p["geometric_candidates"],
                                  lookup_candidates=p["geometric_lookup_candidates"],
                                  min_inliers=p["geometric_min_inliers"],
                                  reprojection_px=p["geometric_reprojection_px"]) if p["geometric_refinement"] else None
    return LocalizerSettings(p, mounting, base_frame, covariance, geometric)
