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
from functools import lru_cache
from typing import Sequence, Tuple

import cv2
import numpy as np

# new databases' thumbnail side (the 16x12 baseline's width): bench/retrieval.py found it ahead of 12, which
# databases of format 2 hold and still answer with; 20 was no better
THUMBNAIL_SIDE = 16
QUERY_OFFSETS_DEG = tuple(range(-30, 31, 10))  # around the query's phase; the training frames take 0
_CELL_PIXELS = 4  # rotate at 4 pixels per thumbnail cell: cheap at any crop, smooth enough for the area filter


def key_size(side: int) -> int:
    """Values in the key of a ``side`` x ``side`` colour thumbnail."""
    return 3 * side * side


def side_of(size: int) -> int:
    """The thumbnail side whose key has ``size`` values (ValueError when none has)."""
    side = int(round(math.sqrt(size / 3.0)))
    if side < 2 or key_size(side) != size:
        raise ValueError(f"{size} values are not the key of a square colour thumbnail")
    return side


@lru_cache(maxsize=4)
def _masks(side: int) -> Tuple[np.ndarray, np.ndarray]:
    """(inscribed disc at the working size [W, W, 1], which key values lie in thumbnail cells wholly inside it):
    only those enter the key, so the disc's edge, common to every frame, adds nothing to the similarity."""
    working = _CELL_PIXELS * side
    centre = (working - 1) / 2.0
    rows, cols = np.mgrid[:working, :working]
    disc = ((rows - centre) ** 2 + (cols - centre) ** 2 <= (working / 2.0) ** 2).astype(np.float32)[..., None]
    inside = np.repeat(cv2.resize(disc, (side, side), interpolation=cv2.INTER_AREA) > 0.999, 3).ravel()
    return disc, inside


def canonical_thumbnails(batch: np.ndarray, phases: np.ndarray, offsets_deg: Sequence[float] = (0.0,),
                         side: int = THUMBNAIL_SIDE) -> np.ndarray:
    """Keys [B, O, 3 * side^2] of network input crops ``batch`` [B, 3, S, S] (float) with roll phases
    ``phases`` [B] (rad): each crop rotated counter-clockwise by its phase plus each offset (deg), masked
    to the inscribed disc, shrunk to a thumbnail whose cells inside the disc are made zero-mean and
    unit-length (the others 0)."""
    batch = np.asarray(batch, dtype=np.float32)
    if batch.ndim != 4 or batch.shape[1] != 3 or batch.shape[2] != batch.shape[3]:
        raise ValueError(f"canonical thumbnails need square 3-channel crops [B, 3, S, S], got {batch.shape}")
    disc, inside = _masks(side)
    working = disc.shape[0]
    keys = np.empty((len(batch), len(offsets_deg), key_size(side)), np.float32)
    centre = ((working - 1) / 2.0, (working - 1) / 2.0)
    for b, (crop, phase) in enumerate(zip(batch, np.asarray(phases, dtype=np.float64))):
        # merging the channel planes costs less than a contiguous copy of the transposed crop
        small = cv2.resize(cv2.merge(list(crop)), (working, working), interpolation=cv2.INTER_AREA)
        for o, offset in enumerate(offsets_deg):
            turn = cv2.getRotationMatrix2D(centre, math.degrees(phase) + float(offset), 1.0)
            turned = cv2.warpAffine(small, turn, (working, working), flags=cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_CONSTANT, borderValue=0) * disc
            keys[b, o] = cv2.resize(turned, (side, side), interpolation=cv2.INTER_AREA).ravel()
    keys -= keys[..., inside].mean(axis=2, keepdims=True)
    keys[..., ~inside] = 0.0
    return keys / np.maximum(np.linalg.norm(keys, axis=2, keepdims=True), 1e-6)
