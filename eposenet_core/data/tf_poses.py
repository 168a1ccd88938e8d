"""Ground truth from a bag's TF: the pose of one frame in another, chained through the frames between.

Motion-capture systems publish a rigid body's pose as TF (``/tf``, world -> body), and a mounting as
``/tf_static``. :class:`TfPoses` reads both topics once and answers the pose of CHILD in WORLD at any
stamp: each moving link is interpolated at that stamp as a pose topic is (:mod:`.pose_matching`:
linear in position, slerp in orientation, no extrapolation past ``max_gap``), static links are
constant, and the links are composed along the tree's path between the two frames (docs/training.md,
"Ground truth from TF"). Quaternions are (w, x, y, z), as everywhere in eposenet_core.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np

from ..geometry import pose_compose, pose_inverse
from .bags import BagError, read_messages, stamp_to_ns
from .pose_matching import MatchedPoses, match_poses

TF_TOPICS = ("/tf", "/tf_static")


@dataclass
class TfLink:
    """The transforms parent -> child over time (one for a static link)."""

    parent: str
    static: bool
    stamps_ns: List[int] = field(default_factory=list)
    positions: List[Tuple[float, float, float]] = field(default_factory=list)
    quaternions: List[Tuple[float, float, float, float]] = field(default_factory=list)


def _frame(name: str) -> str:
    return name[1:] if name.startswith("/") else name  # tf2 drops a leading slash


class TfPoses:
    """The TF tree of a bag: each child frame's link to its parent."""

    def __init__(self, bag: Path):
        self.bag = Path(bag)
        self.links: Dict[str, TfLink] = {}
        for item in read_messages(self.bag, list(TF_TOPICS)):
            for transform in item.message.transforms:
                self._add(transform, item.topic == "/tf_static")
        if not self.links:
            raise BagError(f"{self.bag}: no transforms on /tf or /tf_static")

    def _add(self, transform, static: bool) -> None:
        parent, child = _frame(transform.header.frame_id), _frame(transform.child_frame_id)
        link = self.links.setdefault(child, TfLink(parent, static))
        if link.parent != parent:
            raise BagError(f"{self.bag}: frame '{child}' has two parents in TF ('{link.parent}' and '{parent}')")
        t, r = transform.transform.translation, transform.transform.rotation
        link.stamps_ns.append(stamp_to_ns(transform.header.stamp))
        link.positions.append((t.x, t.y, t.z))
        link.quaternions.append((r.w, r.x, r.y, r.z))

    @property
    def frames(self) -> List[str]:
        return sorted(set(self.links) | {link.parent for link in self.links.values()})

    def _to_root(self, frame: str) -> List[str]:
        """``frame`` and its ancestors up to the tree's root."""
        path = [frame]
        while path[-1] in self.links:
            path.append(self.links[path[-1]].parent)
            if len(path) > len(self.links) + 1:
                raise BagError(f"{self.bag}: TF has a cycle through '{frame}'")
        return path

    def path(self, world: str, child: str) -> Tuple[List[str], List[str]]:
        """The frames from ``world`` and from ``child`` up to their lowest common ancestor (each excluding it)."""
        for name in (world, child):
            if name not in self.frames:
                raise BagError(f"frame '{name}' is not in the bag's TF (frames: {', '.join(self.frames)})")
        up_world, up_child = self._to_root(world), self._to_root(child)
        common = next((f for f in up_child if f in up_world), None)
        if common is None:
            raise BagError(f"frames '{world}' and '{child}' are not connected in the bag's TF (frames: "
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

    def poses(self, world: str, child: str, stamps_ns: np.ndarray, max_gap_ns: int) -> MatchedPoses:
        """The pose of ``child`` in ``world`` at each stamp; a stamp where any moving link of the path has
        no transform within ``max_gap_ns`` is unmatched."""
        stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
        from_world, from_child = self.path(world, child)
        n = len(stamps_ns)
        matched = np.ones(n, bool)
        # each side's pose in the common ancestor, composed link by link from the ancestor down
        sides = []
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
