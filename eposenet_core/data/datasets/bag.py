"""rosbag2 MCAP bags: images from one topic, ground truth from a pose topic or from TF, paired by stamp."""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Dict, Iterator, Optional, Tuple

import numpy as np

from ..bags import BagError, pose_of_message, read_messages, stamp_to_ns, topic_types
from ..image_codec import ImageDecodeError, decode_depth, decode_message
from ..pose_matching import MatchedPoses, match_poses
from ..tf_poses import TF_TOPICS, bag_tf_tree
from ..tf_tree import TfError
from .base import PoseDataset

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped",
              "nav_msgs/msg/Odometry")
DEPTH_GAP_NS = 15_000_000  # a depth image registered to a colour frame is stamped within half a 30 Hz frame of it
LOG = logging.getLogger(__name__)


def pick_topic(types: Dict[str, str], wanted: Optional[str], accepted, what: str, option: str) -> str:
    """The topic the user named, or the only topic of an accepted type; a clear error otherwise."""
    if wanted:
        if wanted not in types:
            raise BagError(f"{what} topic '{wanted}' is not in the bag (topics: {', '.join(sorted(types))})")
        if types[wanted] not in accepted:
            raise BagError(f"{what} topic '{wanted}' has type {types[wanted]}; expected one of {', '.join(accepted)}")
        return wanted
    candidates = sorted(t for t, ty in types.items() if ty in accepted)
    if len(candidates) != 1:
        found = ", ".join(candidates) if candidates else "none"
        raise BagError(f"cannot choose the {what} topic ({found} found); pass {option}")
    return candidates[0]


def message_stamp_ns(message, log_time_ns: int) -> int:
    """The header stamp of a message, or its log time when the stamp is zero."""
    stamp = stamp_to_ns(message.header.stamp)
    return stamp if stamp > 0 else int(log_time_ns)


# How far a ground-truth quaternion's norm may be from 1 before the row counts as corrupt.
UNIT_TOLERANCE = 1e-2


def is_valid_pose(position, quaternion) -> bool:
    """Finite position and a finite quaternion of unit norm (within UNIT_TOLERANCE)."""
    p, q = np.asarray(position, dtype=np.float64), np.asarray(quaternion, dtype=np.float64)
    return bool(np.all(np.isfinite(p)) and np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1) <= UNIT_TOLERANCE)


class BagDataset(PoseDataset):
    """Images of ``image_topic`` with ground truth interpolated from ``pose_topic``, or with ``pose_tf``
    (WORLD, CHILD) from the bag's TF (:mod:`..tf_poses`).

    The bag is streamed, never held: opening it reads the poses and each
    image's stamp (decoding every image once to drop the undecodable), and
    :meth:`iter_images` decodes the kept images in a second pass. Every file of
    a split bag is read. Images farther than ``max_gap_s`` from every pose and
    images that fail to decode are dropped and counted (``dropped_no_pose``,
    ``dropped_undecodable``); pose messages with a non-finite value or a
    quaternion that is not unit are skipped and counted (``skipped_bad_poses``).
    """

    sequential = True
    depth_topic: Optional[str] = None

    def __init__(self, bag: Path, image_topic: Optional[str] = None, pose_topic: Optional[str] = None,
                 max_gap_s: float = 0.1, pose_tf: Optional[Tuple[str, str]] = None):
        self.bag = Path(bag)
        types = topic_types(self.bag)
        self.image_topic = pick_topic(types, image_topic, IMAGE_TYPES, "image", "--image-topic")
        self.pose_tf = pose_tf
        if pose_tf is not None and not any(t in types for t in TF_TOPICS):
            raise BagError(f"{self.bag}: --pose-tf reads /tf and /tf_static, which the bag does not have (topics: "
                           f"{', '.join(sorted(types))})")
        self.pose_topic = None if pose_tf else pick_topic(types, pose_topic, POSE_TYPES, "pose", "--pose-topic")
        image_stamps, pose_stamps, positions, quats = [], [], [], []
        self.dropped_undecodable = self.skipped_bad_poses = 0
        topics = [self.image_topic] + ([self.pose_topic] if self.pose_topic else [])
        for item in read_messages(self.bag, topics):
            stamp = message_stamp_ns(item.message, item.log_time_ns)
            if item.topic == self.image_topic:
                image_stamps.append(stamp if self._decode(item) is not None else -1)
                continue
            p, q = pose_of_message(item.message)
            if not is_valid_pose(p, q):
                self.skipped_bad_poses += 1
                LOG.debug("skipping pose at %d: position %s, quaternion %s", stamp, p, q)
                continue
            pose_stamps.append(stamp)
            positions.append(p)
            quats.append(q)
        if not pose_stamps and pose_tf is None:
            raise BagError(f"{self.bag}: no valid messages on pose topic {self.pose_topic} "
                           f"({self.skipped_bad_poses} skipped as non-finite or not unit quaternions)")
        stamps = np.array(image_stamps, dtype=np.int64)
        decodable = stamps >= 0
        self.dropped_undecodable = int((~decodable).sum())
        if pose_tf is None:
            match = match_poses(np.array(pose_stamps), np.array(positions), np.array(quats), stamps[decodable],
                                int(max_gap_s * 1e9))
        else:
            match = self._tf_match(stamps[decodable], int(max_gap_s * 1e9))
        self.dropped_no_pose = match.dropped - (self.skipped_bad_poses if pose_tf else 0)  # counted once
        # which messages on the image topic are frames of this dataset, in bag order
        self._kept = np.flatnonzero(decodable)[match.matched]
        self.positions, self.quaternions = match.positions, match.quaternions
        self.stamps_ns = stamps[self._kept]
        if self.dropped_no_pose or self.dropped_undecodable or self.skipped_bad_poses:
            LOG.warning("%s: dropped %d images farther than %.3f s from any pose and %d undecodable images; "
                        "skipped %d pose messages that were non-finite or not unit quaternions", self.bag,
                        self.dropped_no_pose, max_gap_s, self.dropped_undecodable, self.skipped_bad_poses)
        if len(self) == 0:
            raise BagError(f"{self.bag}: no image on {self.image_topic} lies within {max_gap_s} s of a pose")

    def use_depth(self, topic: str) -> None:
        """Take each frame's depth from ``topic`` (sensor_msgs/Image, 16UC1 mm or 32FC1 m, registered to the
        colour image, as a RealSense's ``aligned_depth_to_color``): the depth image stamped nearest each
        frame within :data:`DEPTH_GAP_NS`; a frame with none gets no depth (NaN)."""
        self.depth_topic = pick_topic(topic_types(self.bag), topic, IMAGE_TYPES[:1], "depth", "--depth-topic")
        stamps = np.array([message_stamp_ns(item.message, item.log_time_ns)
                           for item in read_messages(self.bag, [self.depth_topic])], dtype=np.int64)
        if len(stamps) == 0:
            raise BagError(f"{self.bag}: no messages on depth topic {self.depth_topic}")
        order = np.argsort(stamps, kind="stable")
        after = np.clip(np.searchsorted(stamps[order], self.stamps_ns), 0, len(stamps) - 1)
        before = np.maximum(after - 1, 0)
        earlier = np.abs(stamps[order[before]] - self.stamps_ns) <= np.abs(stamps[order[after]] - self.stamps_ns)
        nearest = order[np.where(earlier, before, after)]  # each frame's depth message, in bag order
        close = np.abs(stamps[nearest] - self.stamps_ns) <= DEPTH_GAP_NS
        self._depth_messages = np.where(close, nearest, -1)
        if not close.any():
            raise BagError(f"{self.bag}: no depth image on {self.depth_topic} lies within "
                           f"{DEPTH_GAP_NS / 1e6:.0f} ms of a frame on {self.image_topic}")
        if not close.all():
            LOG.warning("%s: %d of %d frames have no depth image within %.0f ms on %s", self.bag,
                        int((~close).sum()), len(self), DEPTH_GAP_NS / 1e6, self.depth_topic)

    def has_depth(self) -> bool:
        return self.depth_topic is not None

    def load_depth(self, index: int) -> np.ndarray:
        """The frame's depth [m] from the depth topic (:meth:`use_depth`): a scan of the bag up to it."""
        if not self.has_depth():
            return super().load_depth(index)
        target = int(self._depth_messages[index])
        if target < 0:
            image = self.load_image(index)
            return np.full(image.shape[:2], np.nan, np.float32)
        for position, item in enumerate(read_messages(self.bag, [self.depth_topic])):
            if position == target:
                try:
                    return decode_depth(item.message)
                except ImageDecodeError as exc:
                    raise BagError(f"{self.bag}: depth image on {self.depth_topic} at {item.log_time_ns}: "
                                   f"{exc}") from exc
        raise BagError(f"{self.bag}: depth image {target} of {self.depth_topic} not found on a second read")

    def _tf_match(self, stamps_ns: np.ndarray, max_gap_ns: int) -> MatchedPoses:
        """The pose of CHILD in WORLD at each image stamp, with non-finite results counted as bad poses."""
        try:
            match = bag_tf_tree(self.bag).poses(*self.pose_tf, stamps_ns, max_gap_ns)
        except TfError as exc:
            raise BagError(str(exc)) from exc
        valid = np.array([is_valid_pose(p, q) for p, q in zip(match.positions, match.quaternions)], dtype=bool)
        self.skipped_bad_poses = int((~valid).sum())
        matched = match.matched.copy()
        matched[np.flatnonzero(matched)[~valid]] = False
        return MatchedPoses(match.positions[valid], match.quaternions[valid], matched)

    def _decode(self, item) -> Optional[np.ndarray]:
        try:
            return decode_message(item.message, item.datatype.endswith("CompressedImage"))
        except ImageDecodeError as exc:
            LOG.debug("skipping frame logged at %d: %s", item.log_time_ns, exc)
            return None

    def iter_images(self) -> Iterator[np.ndarray]:
        """The dataset's images in order, decoded in one pass over the bag."""
        wanted = iter(self._kept)
        target = next(wanted, None)
        for position, item in enumerate(read_messages(self.bag, [self.image_topic])):
            if target is None:
                return
            if position == target:
                image = self._decode(item)
                if image is None:
                    raise BagError(f"{self.bag}: an image that decoded before no longer does (was the bag changed?)")
                yield image
                target = next(wanted, None)

    def load_image(self, index: int) -> np.ndarray:
        """One image by index: a scan of the bag up to it. Bulk readers use :meth:`iter_images`."""
        if not 0 <= index < len(self):
            raise IndexError(index)
        for position, image in enumerate(self.iter_images()):
            if position == index:
                return image
        raise BagError(f"{self.bag}: frame {index} not found on a second read")

    def summary(self) -> Dict:
        return {"format": "bag", "path": str(self.bag), "image_topic": self.image_topic,
                "pose_topic": self.pose_topic, "pose_tf": list(self.pose_tf) if self.pose_tf else None,
                "depth_topic": self.depth_topic,
                "frames": len(self),
                "dropped_no_pose": self.dropped_no_pose, "dropped_undecodable": self.dropped_undecodable,
                "skipped_bad_poses": self.skipped_bad_poses}
