"""A TF tree without ROS: each child frame's transforms from its parent over time, and the pose of one frame
in another at any stamp, chained through the frames between them.

Each moving link is interpolated at the stamp as a pose topic is (:mod:`.pose_matching`: linear in
position, slerp in orientation, never extrapolated past ``max_gap``), a static link is constant, and the
links are composed along the tree's path between the two frames, up to their common ancestor and down
again. The trainer reads a bag's TF into one (``--pose-tf``, :mod:`.tf_poses`); the node keeps one of
the live /tf for map -> odom (docs/node.md). Quaternions are (w, x, y, z), as everywhere in eposenet_core.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Sequence, Tuple

import numpy as np

from ..geometry import pose_compose, pose_inverse
from .pose_matching import MatchedPoses, match_poses


class TfError(ValueError):
    """A frame the tree lacks, two frames it does not connect, or a frame with two parents."""


@dataclass
class TfLink:
    """The transforms parent -> child over time (the last one only, for a static link)."""

    parent: str
    static: bool
    stamps_ns: List[int] = field(default_factory=list)
    positions: List[Sequence[float]] = field(default_factory=list)
    quaternions: List[Sequence[float]] = field(default_factory=list)


def frame_name(name: str) -> str:
    """A frame name as tf2 keys it: without a leading slash."""
    return name[1:] if name.startswith("/") else name


class TfTree:
    """Links by child frame; :meth:`add` them, :meth:`poses` composes them."""

    def __init__(self, source: str = "TF") -> None:
        self.links: Dict[str, TfLink] = {}
        self.source = source  # how errors name the tree ("the bag's TF")

    def add(self, parent: str, child: str, stamp_ns: int, position: Sequence[float], quaternion: Sequence[float],
            static: bool = False) -> None:
        """One transform of ``child`` in ``parent`` at ``stamp_ns``; a static one replaces the link's last."""
        parent, child = frame_name(parent), frame_name(child)
        link = self.links.setdefault(child, TfLink(parent, static))
        if link.parent != parent:
            raise TfError(f"frame '{child}' has two parents in {self.source} ('{link.parent}' and '{parent}')")
        if static:
            link.static, link.stamps_ns, link.positions, link.quaternions = True, [], [], []
        link.stamps_ns.append(int(stamp_ns))
        link.positions.append(tuple(position))
        link.quaternions.append(tuple(quaternion))

    def forget_before(self, stamp_ns: int) -> None:
        """Drop the moving links' transforms older than ``stamp_ns``, keeping each link's newest (a live
        buffer's bound, as tf2's cache time)."""
        for link in self.links.values():
            keep = next((k for k, s in enumerate(link.stamps_ns) if s >= stamp_ns), len(link.stamps_ns) - 1)
            if not link.static and keep > 0:
                del link.stamps_ns[:keep], link.positions[:keep], link.quaternions[:keep]

    @property
    def frames(self) -> List[str]:
        return sorted(set(self.links) | {link.parent for link in self.links.values()})

    def _to_root(self, frame: str) -> List[str]:
        """``frame`` and its ancestors up to the tree's root."""
        path = [frame]
        while path[-1] in self.links:
            path.append(self.links[path[-1]].parent)
            if len(path) > len(self.links) + 1:
                raise TfError(f"{self.source} has a cycle through '{frame}'")
        return path

    def path(self, world: str, child: str) -> Tuple[List[str], List[str]]:
        """The frames from ``world`` and from ``child`` up to their lowest common ancestor (each excluding it)."""
        world, child = frame_name(world), frame_name(child)
        for name in (world, child):
            if name not in self.frames:
                raise TfError(f"frame '{name}' is not in {self.source} (frames: {', '.join(self.frames)})")
        up_world, up_child = self._to_root(world), self._to_root(child)
        common = next((f for f in up_child if f in up_world), None)
        if common is None:
            raise TfError(f"frames '{world}' and '{child}' are not connected in {self.source} (frames: "
                          f"{', '.join(self.frames)})")
        return up_world[:up_world.index(common)], up_child[:up_child.index(common)]

    def _link_at(self, frame: str, stamps_ns: np.ndarray, max_gap_ns: int) -> MatchedPoses:
        """The pose of ``frame`` in its parent at each stamp."""
        link = self.links[frame]
        if link.static:
            n = len(stamps_ns)
            return MatchedPoses(np.tile(link.positions[-1], (n, 1)).astype(np.float64),
                                np.tile(link.quaternions[-1], (n, 1)).astype(np.float64), np.ones(n, bool))
        return match_poses(np.array(link.stamps_ns), np.array(link.positions), np.array(link.quaternions),
                           stamps_ns, max_gap_ns)

    def poses(self, world: str, child: str, stamps_ns: Sequence[int], max_gap_ns: int) -> MatchedPoses:
        """The pose of ``child`` in ``world`` at each stamp; a stamp where any moving link of the path has
        no transform within ``max_gap_ns`` is unmatched."""
        stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
        from_world, from_child = self.path(world, child)
        n = len(stamps_ns)
        matched = np.ones(n, bool)
        sides = []  # each side's pose in the common ancestor
        for frames in (from_world, from_child):
            pose = (np.zeros((n, 3)), np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)))
            for frame in frames:  # nearest the frame first: pose = link(frame) after the links below it
                link = self._link_at(frame, stamps_ns, max_gap_ns)
                full_p, full_q = np.zeros((n, 3)), np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
                full_p[link.matched], full_q[link.matched] = link.positions, link.quaternions
                matched &= link.matched
                pose = pose_compose((full_p, full_q), pose)
            sides.append(pose)
        position, quaternion = pose_compose(pose_inverse(*sides[0]), sides[1])
        return MatchedPoses(position[matched], quaternion[matched], matched)
