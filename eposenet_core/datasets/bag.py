"""rosbag2 MCAP bags: images from one topic, ground truth from a pose topic, paired by stamp."""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np

from ..bag_io import BagError, pose_of_message, read_messages, stamp_to_ns, topic_types
from ..image_codec import ImageDecodeError, decode_message
from ..pose_matching import match_poses
from .base import PoseDataset

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped",
              "nav_msgs/msg/Odometry")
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


class BagDataset(PoseDataset):
    """Images of ``image_topic`` with ground truth interpolated from ``pose_topic``.

    Images farther than ``max_gap_s`` from every pose, and images that fail to
    decode, are dropped and counted (``dropped_no_pose``, ``dropped_undecodable``).
    """

    def __init__(self, bag: Path, image_topic: Optional[str] = None, pose_topic: Optional[str] = None,
                 max_gap_s: float = 0.1):
        self.bag = Path(bag)
        types = topic_types(self.bag)
        self.image_topic = pick_topic(types, image_topic, IMAGE_TYPES, "image", "--image-topic")
        self.pose_topic = pick_topic(types, pose_topic, POSE_TYPES, "pose", "--pose-topic")
        images: List[np.ndarray] = []
        image_stamps, pose_stamps, positions, quats = [], [], [], []
        self.dropped_undecodable = 0
        for item in read_messages(self.bag, [self.image_topic, self.pose_topic]):
            stamp = message_stamp_ns(item.message, item.log_time_ns)
            if item.topic == self.image_topic:
                try:
                    images.append(decode_message(item.message, item.datatype.endswith("CompressedImage")))
                except ImageDecodeError as exc:
                    self.dropped_undecodable += 1
                    LOG.debug("skipping frame at %d: %s", stamp, exc)
                    continue
                image_stamps.append(stamp)
            else:
                p, q = pose_of_message(item.message)
                pose_stamps.append(stamp)
                positions.append(p)
                quats.append(q)
        if not pose_stamps:
            raise BagError(f"{self.bag}: no messages on pose topic {self.pose_topic}")
        match = match_poses(np.array(pose_stamps), np.array(positions), np.array(quats),
                            np.array(image_stamps, dtype=np.int64), int(max_gap_s * 1e9))
        self.dropped_no_pose = match.dropped
        self._images = [im for im, keep in zip(images, match.matched) if keep]
        self.positions, self.quaternions = match.positions, match.quaternions
        self.stamps_ns = np.array(image_stamps, dtype=np.int64)[match.matched]
        if self.dropped_no_pose or self.dropped_undecodable:
            LOG.warning("%s: dropped %d images farther than %.3f s from any pose and %d undecodable images",
                        self.bag, self.dropped_no_pose, max_gap_s, self.dropped_undecodable)
        if len(self) == 0:
            raise BagError(f"{self.bag}: no image on {self.image_topic} lies within {max_gap_s} s of a pose")

    def load_image(self, index: int) -> np.ndarray:
        return self._images[index]

    def summary(self) -> Dict:
        return {"format": "bag", "path": str(self.bag), "image_topic": self.image_topic,
                "pose_topic": self.pose_topic, "frames": len(self),
                "dropped_no_pose": self.dropped_no_pose, "dropped_undecodable": self.dropped_undecodable}
