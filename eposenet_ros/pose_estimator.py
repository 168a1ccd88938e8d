"""Frame -> pose, the inference path the localizer node and offline replay share (no ROS imports).

With an ONNX model this imports neither torch nor escnn: decoding and
preprocessing are numpy/OpenCV and the network runs in onnxruntime.
"""
from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Optional

import numpy as np

from eposenet_core.data.image_codec import ImageDecodeError, decode_message
from eposenet_core.runtime.answer_covariance import answer_fits
from eposenet_core.runtime.geometric_pose import GeometricSettings, refiner_for
from eposenet_core.runtime.intrinsics import CameraIntrinsics
from eposenet_core.runtime.loader import load_pose_model
from eposenet_core.runtime.named_outputs import REFINED, REGRESSION
from eposenet_core.runtime.preprocessing import OversizedFrame
from eposenet_core.runtime.uncertainty import CovarianceFit


class RejectedFrame(ValueError):
    """A frame that yields no pose; ``reason`` is the diagnostics key (a decode failure or 'nan_pose')."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


@dataclass
class PoseEstimate:
    """Camera-to-world position and (w, x, y, z) quaternion of one frame, with the time it took
    (decoding, preprocessing and the network) and, from a model with uncertainty, its calibrated
    standard deviations (position [m], orientation [rad])."""

    position: np.ndarray
    quaternion: np.ndarray
    inference_s: float
    sigma: Optional[np.ndarray] = None
    source: str = REGRESSION  # the answer published: regression, refined or geometric
    fallback: Optional[str] = None  # with a map, why the geometric pose was not taken (runtime/geometric_pose.py)
    fallback_detail: str = ""  # what went wrong, when an error inside the geometric stage was why


class PoseEstimator:
    """Decodes a camera message, preprocesses it as the model was trained and regresses its pose; with a
    localization map beside the model file (and ``geometric`` settings), refines it geometrically, its local
    features detected on a thread of their own while the network runs (docs/geometric.md, "Latency")."""

    def __init__(self, model_path: Path, device: str = "cpu", max_image_pixels: Optional[int] = None,
                 allow_torchscript: bool = False, num_threads: int = 0, refine: bool = True,
                 geometric: Optional[GeometricSettings] = GeometricSettings()):
        self.model = load_pose_model(Path(model_path), device, allow_torchscript, num_threads)
        self.model.refine = refine  # only models whose file carries retrieval data have anything to refine
        self.device = self.model.device
        self.max_image_pixels = max_image_pixels
        # what predict answers: only models whose file carries retrieval data have anything to refine
        self.answer = REFINED if refine and getattr(self.model, "retrieval", None) is not None else REGRESSION
        self.refiner = refiner_for(Path(model_path), self.model, geometric) if refine else None
        self.intrinsics: Optional[CameraIntrinsics] = None  # the camera's (camera_info), else the map's
        self.detector = None if self.refiner is None else ThreadPoolExecutor(1, thread_name_prefix="local_features")
        self.warm_up()

    def covariance_fits(self) -> Dict[str, Optional[CovarianceFit]]:
        """The covariance fit of each answer this estimator may publish with a sigma (runtime/answer_covariance)."""
        return answer_fits(self.model, self.answer == REFINED, self.refiner)

    def warm_up(self, runs: int = 3) -> None:
        """Run the model a few times first: runtimes optimise on their first calls, which would
        otherwise make the first live frames slow (and drop the frames behind them)."""
        preprocessing = self.model.preprocessing
        grey = np.full((preprocessing.image_size, preprocessing.image_size, 3), 128, np.uint8)
        batch, views = preprocessing.for_inference_with_view(grey)
        for _ in range(runs):
            self.model.predict(batch, views)

    def estimate_message(self, message: Any, compressed: bool) -> PoseEstimate:
        """Pose of an Image / CompressedImage message; RejectedFrame says why a frame gives none."""
        start = time.perf_counter()
        try:
            rgb = decode_message(message, compressed, self.max_image_pixels)
        except ImageDecodeError as exc:
            raise RejectedFrame(exc.reason, str(exc)) from exc
        return self.estimate_rgb(rgb, start)

    def estimate_rgb(self, rgb: np.ndarray, start: Optional[float] = None) -> PoseEstimate:
        """Pose of an RGB uint8 image; ``start`` (a perf_counter time) is when its processing began."""
        start = time.perf_counter() if start is None else start
        try:
            batch, views = self.model.preprocessing.for_inference_with_view(rgb)
        except OversizedFrame as exc:
            raise RejectedFrame("extreme_aspect_ratio", str(exc)) from exc
        fallback, detail = None, ""
        if self.refiner is None:
            prediction, source = self.model.predict(batch, views), self.answer
        else:
            pending = self.detector.submit(self.refiner.features, rgb)
            prediction, frames = self.model.refined_and_frames(batch, views, self.refiner.settings.retrieved_frames)
            source = REFINED
            prior = [None if v is None else np.asarray(v[0], np.float64) for v in prediction]
            answer = self.refiner.refine(rgb, *prior, frames[0], self.intrinsics, pending)
            if answer.accepted:
                prediction = (answer.position[None], answer.quaternion[None],
                              None if answer.sigma is None else answer.sigma[None])
                source = answer.source
            else:
                fallback, detail = answer.source, answer.detail
        position = np.asarray(prediction[0][0], dtype=np.float64)
        quaternion = np.asarray(prediction[1][0], dtype=np.float64)
        sigma = None if prediction[2] is None else np.asarray(prediction[2][0], dtype=np.float64)
        elapsed = time.perf_counter() - start
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(quaternion))):
            raise RejectedFrame("nan_pose", "the model returned a non-finite pose")
        if sigma is not None and not np.all(np.isfinite(sigma) & (sigma > 0)):
            raise RejectedFrame("nan_pose", "the model returned a non-finite uncertainty")
        return PoseEstimate(position, quaternion, elapsed, sigma, source, fallback, detail)
