"""Local features for the geometric pose: OpenCV's SIFT keypoints and descriptors, and matches that pass
Lowe's ratio test and a mutual nearest-neighbour check (docs/geometric.md, "Matching"). numpy and OpenCV.
"""
from __future__ import annotations

from typing import Tuple

import cv2
import numpy as np

DETECTOR = "sift"  # what a map's descriptors are: 128 bytes each, compared by L2
DESCRIPTOR_BYTES = 128
RATIO = 0.8        # Lowe's ratio test (Lowe, IJCV 2004)
# SIFT's contrast threshold for new maps and their queries. OpenCV's default, 0.04, found about 100 features
# in a 640x480 frame of the apartment world's plain walls; COLMAP's default peak threshold is about 0.02 in
# OpenCV's units (docs/geometric.md#building-the-map)
CONTRAST = 0.02
OPENCV_CONTRAST = 0.04  # what maps written before the threshold was recorded were detected with


def detect(rgb: np.ndarray, max_features: int, contrast: float = CONTRAST) -> Tuple[np.ndarray, np.ndarray]:
    """(keypoints [N, 2] float32, OpenCV pixel convention; descriptors [N, 128] uint8) of an RGB uint8 image:
    at most ``max_features``, the strongest first, of those above the ``contrast`` threshold."""
    grey = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY) if rgb.ndim == 3 else rgb
    found, descriptors = cv2.SIFT_create(nfeatures=int(max_features),
                                         contrastThreshold=float(contrast)).detectAndCompute(grey, None)
    if descriptors is None or not found:
        return np.zeros((0, 2), np.float32), np.zeros((0, DESCRIPTOR_BYTES), np.uint8)
    points = np.array([k.pt for k in found], np.float32)
    # SIFT's descriptors are float32 holding integers in [0, 255] (OpenCV scales and clips them so)
    return points, np.clip(np.rint(descriptors), 0, 255).astype(np.uint8)


def match(query: np.ndarray, reference: np.ndarray, ratio: float = RATIO) -> Tuple[np.ndarray, np.ndarray]:
    """Indices (into ``query``, into ``reference``) of the pairs that are each other's nearest neighbour and
    whose nearest is closer than ``ratio`` times the query's second nearest.

    One matrix of squared L2 distances serves both directions (a BLAS product: half the work of OpenCV's
    brute-force matcher run both ways, which it replaced: test_geometric_pose checks the pairs agree)."""
    if len(query) == 0 or len(reference) < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    q, r = query.astype(np.float32), reference.astype(np.float32)
    distances = (q * q).sum(1)[:, None] - 2.0 * (q @ r.T) + (r * r).sum(1)[None, :]
    rows = np.arange(len(q))
    two = np.argpartition(distances, 1, axis=1)[:, :2]
    pair = distances[rows[:, None], two]
    nearer = np.argmin(pair, axis=1)
    best, first, second = two[rows, nearer], pair[rows, nearer], pair[rows, 1 - nearer]
    mutual = np.argmin(distances, axis=0)[best] == rows
    keep = mutual & (np.maximum(first, 0.0) < ratio * ratio * np.maximum(second, 0.0))
    return rows[keep].astype(np.int64), best[keep].astype(np.int64)
