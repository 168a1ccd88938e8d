"""The geometric pose: a frame's SIFT features matched against the keyframes the retrieval proposes and those
whose plain thumbnails look most like it, the 2-D to 3-D matches solved by PnP inside RANSAC then refined by
Levenberg-Marquardt on the inliers, with a covariance from the fit; accepted only with enough inliers and
within reach of the network's prior, else the caller keeps the refined pose (docs/geometric.md). numpy and
OpenCV.
"""
from __future__ import annotations

from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Optional, Sequence, Tuple

import cv2
import numpy as np

from .. import geometry
from .frame_thumbnails import most_similar, thumbnail
from .intrinsics import CameraIntrinsics
from .local_features import detect, match
from .localization_map import LocalizationMap, MapError, map_path_for
from .uncertainty import CovarianceFit, chi3_radius

REFERENCE_WIDTH = 640  # the reprojection threshold is given for frames this wide and scales with the width
PRIOR_LEVEL = 0.999    # a prior with sigma reaches as far as this ball of its Gaussian
FRAMES_PER_CANDIDATE = 4  # database frames retrieved per candidate keyframe (neighbouring frames share one)
RANSAC_SEED = 0        # OpenCV's RANSAC draws from its global generator: seeded, a frame gives one answer
# why a frame kept the refined pose (diagnostics keys), or that it took the geometric one
GEOMETRIC, FEW_MATCHES, FEW_INLIERS, DISAGREES = "geometric", "few_matches", "few_inliers", "disagrees_with_prior"
DEGENERATE, FAILED = "degenerate_fit", "geometric_error"  # a fit without a finite covariance; an error inside
Features = Tuple[np.ndarray, np.ndarray]  # a frame's keypoints [N, 2] and descriptors [N, 128]


@dataclass(frozen=True)
class GeometricSettings:
    """How a frame is matched and solved: keyframes matched (from the retrieval, and from the keyframes' plain
    thumbnails where the map holds them), features detected, the RANSAC threshold at :data:`REFERENCE_WIDTH` px
    and its iterations, and the fewest inliers a pose is accepted with."""

    candidates: int = 5
    lookup_candidates: int = 5
    max_features: int = 2000
    reprojection_px: float = 8.0
    iterations: int = 1000
    min_inliers: int = 30

    def __post_init__(self) -> None:
        if self.candidates < 1 or self.max_features < 4 or self.iterations < 1 or self.min_inliers < 4:
            raise ValueError("geometric refinement needs at least 1 candidate, 4 features, 1 iteration and "
                             f"4 inliers: {self}")
        if self.lookup_candidates < 0:
            raise ValueError(f"lookup candidates must be 0 or more, not {self.lookup_candidates}")
        if not self.reprojection_px > 0:
            raise ValueError(f"the reprojection threshold must be positive, not {self.reprojection_px}")

    @property
    def retrieved_frames(self) -> int:
        """How many of the most similar database frames to ask the retrieval for."""
        return FRAMES_PER_CANDIDATE * self.candidates


@dataclass
class GeometricAnswer:
    """One frame's outcome: ``source`` is GEOMETRIC when the pose below was accepted, else why not; the pose
    (camera-to-world) and its calibrated sigma (position [m], orientation [rad]) when PnP found one."""

    source: str
    matches: int
    inliers: int = 0
    position: Optional[np.ndarray] = None
    quaternion: Optional[np.ndarray] = None
    sigma: Optional[np.ndarray] = None      # calibrated; a map without calibration gives the prior's
    raw_sigma: Optional[np.ndarray] = None  # the PnP fit's own, what the calibration is fitted on
    detail: str = ""                        # for FAILED: what went wrong

    @property
    def accepted(self) -> bool:
        return self.source == GEOMETRIC


def pose_covariance(points: np.ndarray, pixels: np.ndarray, rvec: np.ndarray, tvec: np.ndarray,
                    intrinsics: CameraIntrinsics) -> Tuple[float, float]:
    """Per-axis standard deviations (camera position [m], orientation [rad]) of a PnP fit from its
    Gauss-Newton covariance: residual variance times (J^T J)^-1 over (rvec, tvec), carried to the camera
    centre and the rotation by numerical derivatives; isotropic, as the rest of the project's sigmas."""
    projected, jacobian = cv2.projectPoints(points, rvec, tvec, intrinsics.matrix(), intrinsics.coefficients())
    residual = (projected.reshape(-1, 2) - pixels).ravel()
    j = jacobian[:, :6]
    dof = max(len(residual) - 6, 1)
    information = j.T @ j
    if np.linalg.cond(information) > 1e12:
        return float("inf"), float("inf")
    covariance = float(residual @ residual) / dof * np.linalg.inv(information)
    rotation = cv2.Rodrigues(rvec)[0]

    def centre_and_turn(params: np.ndarray) -> np.ndarray:
        turned = cv2.Rodrigues(params[:3])[0]
        change = turned @ rotation.T  # a small rotation: half its skew part's entries are its angle vector
        angle = 0.5 * np.array([change[2, 1] - change[1, 2], change[0, 2] - change[2, 0], change[1, 0] - change[0, 1]])
        return np.concatenate([-turned.T @ params[3:], angle])

    base, step = np.concatenate([rvec.ravel(), tvec.ravel()]), 1e-6
    origin = centre_and_turn(base)
    derivative = np.stack([(centre_and_turn(base + step * e) - origin) / step for e in np.eye(6)], axis=1)
    carried = derivative @ covariance @ derivative.T
    return (float(np.sqrt(np.trace(carried[:3, :3]) / 3.0)), float(np.sqrt(np.trace(carried[3:, 3:]) / 3.0)))


def capped_sigma(raw: np.ndarray, inliers: int, cap: Optional[float]) -> np.ndarray:
    """The PnP fit's ``raw`` sigma as if it rested on at most ``cap`` inliers (docs/geometric.md,
    "Calibration"): the Gauss-Newton covariance shrinks as 1/sqrt(inliers) as though every match erred on its
    own, but matches of one surface in one keyframe share their errors, so a frame is promised no more from
    inliers beyond the count its calibration frames typically had. ``cap`` None (a map calibrated before it):
    ``raw`` as it is."""
    raw = np.asarray(raw, np.float64)
    return raw if cap is None or inliers <= cap else raw * float(np.sqrt(inliers / cap))


def solve_pnp(points: np.ndarray, pixels: np.ndarray, intrinsics: CameraIntrinsics, threshold_px: float,
              iterations: int) -> Optional[Tuple[np.ndarray, np.ndarray, np.ndarray, Tuple[float, float]]]:
    """(camera position [3], camera-to-world rotation [3, 3], inlier mask, raw sigma) of 3-D points seen at
    ``pixels`` (distorted, OpenCV convention), or None when RANSAC finds no pose.

    RANSAC runs AP3P on minimal samples; the best model's inliers are refined by Levenberg-Marquardt, the
    inliers taken again at the threshold and refined once more (a final local optimisation)."""
    points = np.ascontiguousarray(points, np.float64)
    pixels = np.ascontiguousarray(pixels, np.float64)
    matrix, coefficients = intrinsics.matrix(), intrinsics.coefficients()
    cv2.setRNGSeed(RANSAC_SEED)
    found, rvec, tvec, inliers = cv2.solvePnPRansac(points, pixels, matrix, coefficients, iterationsCount=iterations,
                                                    reprojectionError=threshold_px, confidence=0.9999,
                                                    flags=cv2.SOLVEPNP_AP3P)
    if not found or inliers is None or len(inliers) < 4:
        return None
    mask = np.zeros(len(points), bool)
    mask[inliers.ravel()] = True
    for _ in range(2):
        rvec, tvec = cv2.solvePnPRefineLM(points[mask], pixels[mask], matrix, coefficients, rvec, tvec)
        projected, _ = cv2.projectPoints(points, rvec, tvec, matrix, coefficients)
        within = np.linalg.norm(projected.reshape(-1, 2) - pixels, axis=1) <= threshold_px
        if within.sum() < 4:
            return None
        mask = within
    sigma = pose_covariance(points[mask], pixels[mask], rvec, tvec, intrinsics)
    rotation = cv2.Rodrigues(rvec)[0]
    return -rotation.T @ tvec.ravel(), rotation.T, mask, sigma


def first_unique(keyframes: np.ndarray) -> np.ndarray:
    """``keyframes`` in their order, each once."""
    _, first = np.unique(keyframes, return_index=True)
    return keyframes[np.sort(first)]


def candidate_keyframes(lmap: LocalizationMap, frames: Sequence[int], count: int,
                        looked_up: Sequence[int] = ()) -> np.ndarray:
    """The keyframes to match: at most ``count`` nearest to the retrieved database ``frames``, in the retrieval's
    order, taken in turn with the keyframes ``looked_up`` by their thumbnails (most similar first), each once."""
    retrieved = first_unique(lmap.frame_keyframes[np.asarray(frames, np.int64)])[:count]
    looked_up = np.asarray(looked_up, np.int64)
    turns = np.full((max(len(retrieved), len(looked_up)), 2), -1, np.int64)
    turns[:len(retrieved), 0], turns[:len(looked_up), 1] = retrieved, looked_up
    order = turns.ravel()
    return first_unique(order[order >= 0])


def prior_limits(lmap: LocalizationMap, prior_sigma: Optional[np.ndarray]) -> Tuple[float, float]:
    """How far (m, deg) a geometric pose may lie from the network's prior: the map's limits (fitted at
    export) or, for a prior with sigma, its :data:`PRIOR_LEVEL` ball where that reaches further."""
    limit_m, limit_deg = lmap.metadata.get("prior_limits") or (float("inf"), 180.0)
    if prior_sigma is not None and np.all(np.isfinite(prior_sigma)):
        radius = chi3_radius(PRIOR_LEVEL)
        limit_m = max(limit_m, radius * float(prior_sigma[0]))
        limit_deg = max(limit_deg, float(np.degrees(radius * prior_sigma[1])))
    return float(limit_m), float(limit_deg)


class GeometricRefiner:
    """A localization map and the settings to localize frames against it."""

    def __init__(self, lmap: LocalizationMap, settings: GeometricSettings = GeometricSettings()):
        self.map = lmap
        self.settings = settings
        calibration: Optional[Dict[str, Any]] = lmap.metadata.get("calibration")
        self.factors = None if not calibration else np.array(
            [float(calibration["position"]), float(calibration["orientation"])])
        cap = None if not calibration else calibration.get("inlier_cap")
        self.inlier_cap: Optional[float] = None if cap is None else float(cap)

    @property
    def covariance(self) -> Optional[CovarianceFit]:
        """The covariance fit of the calibrated geometric sigma; None for a map without one (uncalibrated, or
        written before the fits)."""
        fitted = (self.map.metadata.get("calibration") or {}).get("covariance")
        return None if fitted is None else CovarianceFit.from_dict(fitted)

    def features(self, rgb: np.ndarray) -> Features:
        """The frame's local features as the map's were detected: what :meth:`solve` matches. It needs no
        retrieval, so a caller may compute it while the network runs (``pending`` below)."""
        return detect(rgb, self.settings.max_features, self.map.contrast)

    def looked_up(self, rgb: np.ndarray) -> np.ndarray:
        """The :attr:`GeometricSettings.lookup_candidates` keyframes whose plain thumbnails are most like the
        frame's; none for a map without thumbnails (format 1)."""
        thumbs, count = self.map.keyframe_thumbnails, self.settings.lookup_candidates
        if thumbs is None or count == 0:
            return np.zeros(0, np.int64)
        return most_similar(thumbs, thumbnail(rgb), count)

    def solve(self, rgb: np.ndarray, frames: Sequence[int], intrinsics: Optional[CameraIntrinsics] = None,
              pending: Optional["Future[Features]"] = None) -> GeometricAnswer:
        """The geometric pose of an RGB frame from the keyframes nearest the retrieved database ``frames``
        (no prior check); ``intrinsics`` of the frame's camera, by default the map's scaled to its size;
        ``pending`` the frame's :meth:`features` being computed elsewhere, else they are computed here."""
        height, width = rgb.shape[:2]
        intrinsics = (intrinsics or self.map.intrinsics).for_size(width, height)
        keypoints, descriptors = self.features(rgb) if pending is None else pending.result()
        points, pixels, used = [], [], np.zeros(len(keypoints), bool)
        for keyframe in candidate_keyframes(self.map, frames, self.settings.candidates, self.looked_up(rgb)):
            map_points, map_descriptors = self.map.features(int(keyframe))
            query, reference = match(descriptors, map_descriptors)
            fresh = ~used[query]  # a query feature counts once, for the best-ranked keyframe it matches
            used[query[fresh]] = True
            points.append(map_points[reference[fresh]])
            pixels.append(keypoints[query[fresh]])
        count = int(used.sum())
        if count < self.settings.min_inliers:
            return GeometricAnswer(FEW_MATCHES, count)
        threshold = self.settings.reprojection_px * width / REFERENCE_WIDTH
        solved = solve_pnp(np.concatenate(points), np.concatenate(pixels), intrinsics, threshold,
                           self.settings.iterations)
        if solved is None:
            return GeometricAnswer(FEW_INLIERS, count)
        position, rotation, mask, sigma = solved
        inliers = int(mask.sum())
        raw = np.asarray(sigma, np.float64)
        if not np.all(np.isfinite(raw) & (raw > 0)):
            return GeometricAnswer(DEGENERATE, count, inliers)
        return GeometricAnswer(GEOMETRIC if inliers >= self.settings.min_inliers else FEW_INLIERS, count, inliers,
                               position, geometry.matrix_to_quaternion(rotation),
                               None if self.factors is None else capped_sigma(raw, inliers, self.inlier_cap)
                               * self.factors, raw)

    def refine(self, rgb: np.ndarray, prior_position: np.ndarray, prior_quaternion: np.ndarray,
               prior_sigma: Optional[np.ndarray], frames: Sequence[int],
               intrinsics: Optional[CameraIntrinsics] = None, pending: Optional["Future[Features]"] = None
               ) -> GeometricAnswer:
        """:meth:`solve`, then accepted only within :func:`prior_limits` of the network's prior pose; an error
        inside (OpenCV's, a singular fit, a frame the intrinsics cannot be resized to) is a FAILED answer, so
        the caller keeps the refined pose."""
        try:
            answer = self.solve(rgb, frames, intrinsics, pending)
        except (cv2.error, np.linalg.LinAlgError, ValueError) as exc:
            return GeometricAnswer(FAILED, 0, detail=f"{type(exc).__name__}: {str(exc).splitlines()[0][:200]}")
        if not answer.accepted:
            return answer
        limit_m, limit_deg = prior_limits(self.map, prior_sigma)
        shift = float(np.linalg.norm(answer.position - prior_position))
        turn = float(geometry.orientation_error_deg(answer.quaternion, prior_quaternion))
        if shift > limit_m or turn > limit_deg:
            answer.source = DISAGREES
        if answer.sigma is None:  # an uncalibrated map: the PnP fit's own sigma would claim far too much
            answer.sigma = prior_sigma
        return answer


def refiner_for(model_path: Path, model: Any, settings: Optional[GeometricSettings] = GeometricSettings()
                ) -> Optional[GeometricRefiner]:
    """The geometric refinement of a loaded model, when ``settings`` ask for it and the model's map lies beside
    its file; MapError when that map is unusable or does not fit the model's retrieval data."""
    path = map_path_for(model_path)
    if settings is None or not path.is_file():
        return None
    retrieval = getattr(model, "retrieval", None)
    if retrieval is None:
        raise MapError(f"{path} needs the model's retrieval data, which {model_path} lacks")
    lmap = LocalizationMap.load(path)
    if len(lmap.frame_keyframes) != len(retrieval) or not np.allclose(lmap.frame_positions, retrieval.positions,
                                                                      atol=1e-3):
        raise MapError(f"{path} maps other frames ({len(lmap.frame_keyframes)}) than the model's retrieval holds "
                       f"({len(retrieval)}): export the model and its map together")
    return GeometricRefiner(lmap, settings)
