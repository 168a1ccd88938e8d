"""Pair timestamped frames with a timestamped pose stream: interpolate between bracketing poses.

Used by the bag loader (images with ground truth) and by replay (estimates
with ground truth). Position is interpolated linearly, orientation by slerp.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import slerp


@dataclass
class MatchedPoses:
    """Poses at the query stamps that could be matched, and which queries those were."""

    positions: np.ndarray
    quaternions: np.ndarray
    matched: np.ndarray  # bool mask over the queries

    @property
    def dropped(self) -> int:
        return int((~self.matched).sum())


def match_poses(pose_stamps_ns: np.ndarray, positions: np.ndarray, quaternions: np.ndarray,
                query_stamps_ns: np.ndarray, max_gap_ns: int) -> MatchedPoses:
    """Pose at each query stamp, interpolated between the two poses that bracket it.

    A query farther than ``max_gap_ns`` from every pose is unmatched; so is one
    between two poses that are both farther than that (a gap in the ground
    truth), and one outside the pose stream's time range by more than the gap
    (held at the end pose when within it; never extrapolated).
    """
    order = np.argsort(pose_stamps_ns, kind="stable")
    stamps = np.asarray(pose_stamps_ns, dtype=np.int64)[order]
    pos = np.asarray(positions, dtype=np.float64)[order]
    quat = np.asarray(quaternions, dtype=np.float64)[order]
    query = np.asarray(query_stamps_ns, dtype=np.int64)
    n = len(query)
    if len(stamps) == 0:
        return MatchedPoses(np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(n, dtype=bool))
    right = np.clip(np.searchsorted(stamps, query, side="left"), 0, len(stamps) - 1)
    left = np.clip(right - 1, 0, len(stamps) - 1)
    exact = stamps[right] == query
    left = np.where(exact, right, left)
    gap = np.minimum(np.abs(query - stamps[left]), np.abs(stamps[right] - query))
    matched = gap <= max_gap_ns
    span = (stamps[right] - stamps[left]).astype(np.float64)
    fraction = np.where(span > 0, (query - stamps[left]) / np.where(span > 0, span, 1.0), 0.0)
    fraction = np.clip(fraction, 0.0, 1.0)
    out_pos = pos[left] + fraction[:, None] * (pos[right] - pos[left])
    out_quat = slerp(quat[left], quat[right], fraction)
    return MatchedPoses(out_pos[matched], out_quat[matched], matched)
