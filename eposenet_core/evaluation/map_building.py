"""Building a localization map from a run's data: keyframes chosen by pose spacing, their SIFT features
placed in 3-D through the frame's depth where the data has it, else triangulated with a neighbouring
frame of known pose (docs/geometric.md, "Building the map")."""
from __future__ import annotations

import logging
from typing import Optional, Tuple

import cv2
import numpy as np

from .. import geometry
from ..data.datasets.base import PoseDataset
from ..runtime.frame_thumbnails import thumbnail
from ..runtime.intrinsics import CameraIntrinsics
from ..runtime.local_features import CONTRAST, DETECTOR, detect, match
from ..runtime.localization_map import MAP_FORMAT, LocalizationMap

LOG = logging.getLogger("eposenet.map")
SPACING_M, SPACING_DEG = 0.15, 15.0  # a new keyframe where no keyframe lies within both
MAP_FEATURES = 2000
DEPTH_STEP = 0.05          # a feature whose 3x3 depths spread more than this share of its depth sits on an edge
TRIANGULATION_PX = 2.0     # largest reprojection error of a triangulated point in either frame
MIN_PARALLAX_DEG = 1.0     # smallest angle between the two rays of a triangulated point
PARTNER_MAX_TURN_DEG = 30.0
PLACEMENTS = ("auto", "depth", "triangulation")


def pose_distances(positions: np.ndarray, quaternions: np.ndarray, position: np.ndarray, quaternion: np.ndarray,
                   spacing_m: float, spacing_deg: float) -> np.ndarray:
    """Each pose's distance to one pose in keyframe spacings: metres over ``spacing_m`` plus degrees over
    ``spacing_deg``."""
    shift = np.linalg.norm(positions - position, axis=1)
    turn = geometry.orientation_error_deg(quaternions, np.broadcast_to(quaternion, quaternions.shape))
    return shift / spacing_m + turn / spacing_deg


def select_keyframes(positions: np.ndarray, quaternions: np.ndarray, spacing_m: float = SPACING_M,
                     spacing_deg: float = SPACING_DEG) -> np.ndarray:
    """Indices of frames, in recording order, each further than ``spacing_m`` or turned more than
    ``spacing_deg`` from every keyframe before it."""
    chosen = [0]
    for i in range(1, len(positions)):
        shift = np.linalg.norm(positions[chosen] - positions[i], axis=1)
        turn = geometry.orientation_error_deg(quaternions[chosen], np.broadcast_to(quaternions[i], (len(chosen), 4)))
        if np.all((shift > spacing_m) | (turn > spacing_deg)):
            chosen.append(i)
    return np.asarray(chosen, np.int64)


def back_projected(keypoints: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics, position: np.ndarray,
                   quaternion: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """(mask of the keypoints with a depth off any edge, their 3-D points in the map frame)."""
    h, w = depth.shape
    cols = np.clip(np.rint(keypoints[:, 0]).astype(int), 1, w - 2)
    rows = np.clip(np.rint(keypoints[:, 1]).astype(int), 1, h - 2)
    around = np.stack([depth[rows + dr, cols + dc] for dr in (-1, 0, 1) for dc in (-1, 0, 1)], axis=1)
    z = depth[rows, cols]
    with np.errstate(invalid="ignore"):
        keep = np.isfinite(around).all(axis=1) & (z > 0) & (np.ptp(around, axis=1) <= DEPTH_STEP * z)
    if not keep.any():  # a blank wall gives no features, or none with a depth
        return keep, np.zeros((0, 3))
    rays = cv2.undistortPoints(keypoints[keep].reshape(-1, 1, 2).astype(np.float64), intrinsics.matrix(),
                               intrinsics.coefficients()).reshape(-1, 2)
    camera = np.column_stack([rays, np.ones(len(rays))]) * z[keep, None]
    return keep, camera @ geometry.quaternion_to_matrix(quaternion).T + position


def triangulated(first: Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                 second: Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                 intrinsics: CameraIntrinsics) -> Tuple[np.ndarray, np.ndarray]:
    """(indices into the first frame's keypoints, their 3-D points) triangulated from two frames, each given
    as (keypoints, descriptors, position, quaternion): mutual ratio-test matches, kept where both rays see the
    point in front within :data:`TRIANGULATION_PX` and at least :data:`MIN_PARALLAX_DEG` apart."""
    a, b = match(first[1], second[1])
    if len(a) < 8:
        return np.zeros(0, np.int64), np.zeros((0, 3))
    matrix, coefficients = intrinsics.matrix(), intrinsics.coefficients()
    projections, rays = [], []
    for (keypoints, _, position, quaternion), index in ((first, a), (second, b)):
        rotation = geometry.quaternion_to_matrix(quaternion)
        projections.append(np.hstack([rotation.T, (-rotation.T @ position)[:, None]]))
        rays.append(cv2.undistortPoints(keypoints[index].reshape(-1, 1, 2).astype(np.float64), matrix,
                                        coefficients).reshape(-1, 2))
    homogeneous = cv2.triangulatePoints(projections[0], projections[1], rays[0].T, rays[1].T)
    with np.errstate(divide="ignore", invalid="ignore"):
        points = (homogeneous[:3] / homogeneous[3]).T
    keep = np.all(np.isfinite(points), axis=1)
    directions = []
    for (keypoints, _, position, quaternion), index, projection in ((first, a, projections[0]),
                                                                    (second, b, projections[1])):
        in_camera = points @ projection[:, :3].T + projection[:, 3]
        keep &= in_camera[:, 2] > 0
        rvec = cv2.Rodrigues(projection[:, :3])[0]
        pixels, _ = cv2.projectPoints(np.nan_to_num(points), rvec, projection[:, 3], matrix, coefficients)
        keep &= np.linalg.norm(pixels.reshape(-1, 2) - keypoints[index], axis=1) <= TRIANGULATION_PX
        directions.append(points - position)
    cosine = np.sum(directions[0] * directions[1], axis=1) / np.maximum(
        np.linalg.norm(directions[0], axis=1) * np.linalg.norm(directions[1], axis=1), 1e-12)
    keep &= np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))) >= MIN_PARALLAX_DEG
    return a[keep], points[keep]


def partner_frame(frames: PoseDataset, index: int, spacing_m: float) -> Optional[int]:
    """The frame to triangulate frame ``index``'s features with: the furthest within three keyframe
    spacings that looks the same way (turned at most :data:`PARTNER_MAX_TURN_DEG`)."""
    shift = np.linalg.norm(frames.positions - frames.positions[index], axis=1)
    turn = geometry.orientation_error_deg(frames.quaternions,
                                          np.broadcast_to(frames.quaternions[index], frames.quaternions.shape))
    usable = (turn <= PARTNER_MAX_TURN_DEG) & (shift <= 3 * spacing_m) & (shift > 0.1 * spacing_m)
    return int(np.argmax(np.where(usable, shift, -1.0))) if usable.any() else None


def build_map(train: PoseDataset, database_positions: np.ndarray, database_quaternions: np.ndarray,
              intrinsics: CameraIntrinsics, spacing_m: float = SPACING_M, spacing_deg: float = SPACING_DEG,
              max_features: int = MAP_FEATURES, placement: str = "auto", contrast: float = CONTRAST
              ) -> LocalizationMap:
    """The map of the training frames ``train``: keyframes among them, and for every retrieval database frame
    (the training frames) its nearest keyframe by pose. The
    calibration and prior limits are left for :func:`geometric_inference.calibrate_map` to fit. ``placement``
    (PLACEMENTS) puts the features in 3-D through the depth images or by triangulation; 'auto': depth where
    the data has it registered to its colour images."""
    if placement not in PLACEMENTS:
        raise ValueError(f"map points are placed by one of {', '.join(PLACEMENTS)}, not '{placement}'")
    if placement == "depth" and not train.has_depth():
        raise ValueError("--map-points depth: this data has no depth images")
    keyframes = select_keyframes(train.positions, train.quaternions, spacing_m, spacing_deg)
    use_depth = placement == "depth" or (placement == "auto" and train.depth_registered())
    LOG.info("mapping %d keyframes of %d training frames (%s)", len(keyframes), len(train),
             "features placed by depth" if use_depth else "features triangulated with a neighbouring frame")
    offsets, keypoints, points, descriptors, thumbs = [0], [], [], [], []
    for key in keyframes:
        rgb = train.load_image(int(key))
        thumbs.append(thumbnail(rgb))
        camera = intrinsics.for_size(rgb.shape[1], rgb.shape[0])
        found, described = detect(rgb, max_features, contrast)
        if use_depth:
            keep, placed = back_projected(found, train.load_depth(int(key)), camera, train.positions[key],
                                          train.quaternions[key])
            kept = np.flatnonzero(keep)
        else:
            partner = partner_frame(train, int(key), spacing_m)
            kept, placed = np.zeros(0, np.int64), np.zeros((0, 3))
            if partner is not None:
                other = detect(train.load_image(partner), max_features, contrast)
                kept, placed = triangulated((found, described, train.positions[key], train.quaternions[key]),
                                            (*other, train.positions[partner], train.quaternions[partner]), camera)
        keypoints.append(found[kept])
        points.append(np.asarray(placed, np.float32))
        descriptors.append(described[kept])
        offsets.append(offsets[-1] + len(kept))
    nearest = np.array([np.argmin(pose_distances(train.positions[keyframes], train.quaternions[keyframes], p, q,
                                                 spacing_m, spacing_deg))
                        for p, q in zip(database_positions, database_quaternions)], np.int64)
    size = train.load_image(0).shape
    metadata = {"format": MAP_FORMAT, "detector": DETECTOR, "max_features": max_features, "contrast": contrast,
                "intrinsics": intrinsics.for_size(size[1], size[0]).to_list(), "spacing_m": spacing_m,
                "spacing_deg": spacing_deg, "placement": "depth" if use_depth else "triangulation",
                "calibration": None, "prior_limits": None}
    return LocalizationMap(keyframes, train.positions[keyframes].astype(np.float64),
                           train.quaternions[keyframes].astype(np.float64), nearest,
                           np.asarray(database_positions, np.float32), np.asarray(offsets, np.int64),
                           np.concatenate(keypoints).astype(np.float32), np.concatenate(points).astype(np.float32),
                           np.concatenate(descriptors).astype(np.uint8), metadata, np.stack(thumbs))
