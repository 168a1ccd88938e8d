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
    whose nearest is closer than ``ratio`` times the query's second nearest."""
    if len(query) == 0 or len(reference) < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    q, r = query.astype(np.float32), reference.astype(np.float32)
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    forward = matcher.knnMatch(q, r, k=2)
    backward = matcher.match(r, q)
    back = np.full(len(r), -1, np.int64)
    for m in backward:
        back[m.queryIdx] = m.trainIdx
    pairs = [(m[0].queryIdx, m[0].trainIdx) for m in forward
             if len(m) == 2 and m[0].distance < ratio * m[1].distance and back[m[0].trainIdx] == m[0].queryIdx]
    if not pairs:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    found = np.asarray(pairs, np.int64)
    return found[:, 0], found[:, 1]
