"""Plain 16x12 thumbnails: each image shrunk by the area filter to 16x12 colour pixels, zero-mean and unit-norm.

The nearest-neighbour baseline every accuracy table sets beside E-PoseNet compares frames by them (Sattler
et al., CVPR 2019), and the geometric pose takes candidate keyframes from them beside the network's
retrieval: removing the mean and the norm makes them blind to exposure and gain, so under other light they
still find the place when the network's keys do not (docs/geometric.md#localizing-a-frame). numpy and OpenCV.
"""
from __future__ import annotations

from typing import Tuple

import cv2
import numpy as np

THUMBNAIL = (16, 12)  # width, height


def thumbnail(image: np.ndarray, size: Tuple[int, int] = THUMBNAIL) -> np.ndarray:
    """[w*h*c] float32, zero-mean and unit-norm: ``image`` (uint8, H x W or H x W x C) shrunk to ``size``."""
    small = cv2.resize(np.ascontiguousarray(image), size, interpolation=cv2.INTER_AREA).astype(np.float32).ravel()
    small -= small.mean()
    return small / max(float(np.linalg.norm(small)), 1e-6)


def most_similar(keys: np.ndarray, query: np.ndarray, count: int) -> np.ndarray:
    """Indices of the ``count`` rows of ``keys`` [N, D] nearest ``query`` [D], nearest first: for unit-norm
    vectors the largest dot products are the smallest L2 distances."""
    similarity = keys @ query
    count = min(count, len(similarity))
    if count <= 0:
        return np.zeros(0, np.int64)
    best = np.argpartition(-similarity, count - 1)[:count]
    return best[np.argsort(-similarity[best], kind="stable")].astype(np.int64)
