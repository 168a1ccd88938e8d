"""Roll-canonical thumbnails: the retrieval key that finds a training frame by its looks whatever the roll.

A 16x12 thumbnail lookup is the strongest baseline in bench/RESULTS.md but
falls apart once the camera rolls. The equivariant head's roll phase theta
turns with the image (rotating the image counter-clockwise by ``a`` lowers
theta by ``a``), so the network's input crop rotated counter-clockwise by
theta looks the same whatever the roll: the canonical view. Its thumbnail,
inside the inscribed disc (the corners leave and enter the crop as it turns),
is the key. The phase is only as exact as the regression, so a query is also
shrunk at a few offsets around its phase and the best match wins; the
winning offset corrects the neighbour's roll. Heads without a phase give 0:
the key is the upright crop's thumbnail. See docs/retrieval.md.
"""
from __future__ import annotations

import math
from typing import Sequence

import cv2
import numpy as np

THUMBNAIL_SIDE = 12  # the 16x12 baseline's size, square: 432 values, of which the 288 inside the disc vary
KEY_SIZE = 3 * THUMBNAIL_SIDE ** 2
QUERY_OFFSETS_DEG = tuple(range(-30, 31, 10))  # around the query's phase; the training frames take 0
_WORKING_SIDE = 4 * THUMBNAIL_SIDE  # rotate at this size: 4 pixels per thumbnail cell, cheap at any crop


def _disc(side: int) -> np.ndarray:
    centre = (side - 1) / 2.0
    rows, cols = np.mgrid[:side, :side]
    return ((rows - centre) ** 2 + (cols - centre) ** 2 <= (side / 2.0) ** 2).astype(np.float32)[..., None]


_DISC = _disc(_WORKING_SIDE)
# the thumbnail cells wholly inside the disc: only they enter the key, so the disc's edge, common to every
# frame, adds nothing to the similarity
_INSIDE = np.repeat(cv2.resize(_DISC, (THUMBNAIL_SIDE, THUMBNAIL_SIDE), interpolation=cv2.INTER_AREA) > 0.999,
                    3).ravel()


def canonical_thumbnails(batch: np.ndarray, phases: np.ndarray, offsets_deg: Sequence[float] = (0.0,)
                         ) -> np.ndarray:
    """Keys [B, O, 3 * side^2] of network input crops ``batch`` [B, 3, S, S] (float) with roll phases
    ``phases`` [B] (rad): each crop rotated counter-clockwise by its phase plus each offset (deg), masked
    to the inscribed disc, shrunk to a thumbnail whose cells inside the disc are made zero-mean and
    unit-length (the others 0)."""
    batch = np.asarray(batch, dtype=np.float32)
    if batch.ndim != 4 or batch.shape[1] != 3 or batch.shape[2] != batch.shape[3]:
        raise ValueError(f"canonical thumbnails need square 3-channel crops [B, 3, S, S], got {batch.shape}")
    keys = np.empty((len(batch), len(offsets_deg), KEY_SIZE), np.float32)
    centre = ((_WORKING_SIDE - 1) / 2.0, (_WORKING_SIDE - 1) / 2.0)
    for b, (crop, phase) in enumerate(zip(batch, np.asarray(phases, dtype=np.float64))):
        small = cv2.resize(np.ascontiguousarray(crop.transpose(1, 2, 0)), (_WORKING_SIDE, _WORKING_SIDE),
                           interpolation=cv2.INTER_AREA)
        for o, offset in enumerate(offsets_deg):
            turn = cv2.getRotationMatrix2D(centre, math.degrees(phase) + float(offset), 1.0)
            turned = cv2.warpAffine(small, turn, (_WORKING_SIDE, _WORKING_SIDE), flags=cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_CONSTANT, borderValue=0) * _DISC
            keys[b, o] = cv2.resize(turned, (THUMBNAIL_SIDE, THUMBNAIL_SIDE), interpolation=cv2.INTER_AREA).ravel()
    keys -= keys[..., _INSIDE].mean(axis=2, keepdims=True)
    keys[..., ~_INSIDE] = 0.0
    return keys / np.maximum(np.linalg.norm(keys, axis=2, keepdims=True), 1e-6)
