"""Read and write rosbag2 MCAP bags without ROS: the ``mcap`` and ``mcap-ros2-support`` packages.

A bag is a folder with ``metadata.yaml`` and ``NAME_0.mcap`` (what
``ros2 bag record`` makes and ``ros2 bag play`` takes); readers also accept a
bare ``.mcap`` file. Messages are CDR-encoded with ros2msg schemas, so
rosbag2 and the independent ``rosbags`` library read what we write.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Iterable, Iterator, List, Optional, Sequence, Tuple

import yaml
from mcap.reader import NonSeekingReader, make_reader
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer

from .ros_msgdefs import ros_type_name, schema_text


class BagError(RuntimeError):
    """A bag that cannot be opened or read to the end; says which file and how far it got."""

    def __init__(self, message: str, messages_read: int = 0):
        super().__init__(message)
        self.messages_read = messages_read


def mcap_paths(bag: Path) -> List[Path]:
    """Every MCAP file of a bag, in order: a bag folder's files (from metadata.yaml when present, as a
    split bag lists them) or a bare .mcap path."""
    bag = Path(bag)
    if bag.is_file():
        return [bag]
    if not bag.is_dir():
        raise BagError(f"{bag}: no such bag (expected a bag folder or a .mcap file)")
    metadata = bag / "metadata.yaml"
    if metadata.is_file():
        info = yaml.safe_load(metadata.read_text()).get("rosbag2_bagfile_information", {})
        files = info.get("relative_file_paths") or []
        if files:
            missing = [f for f in files if not (bag / f).is_file()]
            if missing:
                raise BagError(f"{bag}: metadata.yaml lists files that are not there: {', '.join(missing)}")
            return [bag / f for f in files]
    found = sorted(bag.glob("*.mcap"))
    if not found:
        raise BagError(f"{bag}: folder holds no .mcap file")
    return found


def is_bag(path: Optional[Path]) -> bool:
    """Whether ``path`` looks like a rosbag2 MCAP bag (folder or bare file)."""
    if path is None:
        return False
    path = Path(path)
    if path.is_file():
        return path.suffix == ".mcap"
    return path.is_dir() and ((path / "metadata.yaml").is_file() or any(path.glob("*.mcap")))


@dataclass
class BagMessage:
    """One decoded message: its topic, ROS type, log time (ns) and the decoded object."""

    topic: str
    datatype: str
    log_time_ns: int
    message: Any


def read_messages(bag: Path, topics: Optional[Sequence[str]] = None, decode: bool = True) -> Iterator[BagMessage]:
    """Messages of ``topics`` (all when None) in file order, decoded or (``decode=False``) as CDR bytes.

    A truncated or corrupt file raises :class:`BagError` naming the file and
    the number of messages read before the damage; everything yielded before
    it is valid.
    """
    count = 0
    wanted = list(topics) if topics else None
    for path in mcap_paths(bag):
        read_here = 0
        try:
            with open(path, "rb") as stream:
                # a linear pass holds one chunk at a time; mcap's seeking reader, asked for file order,
                # expands every chunk of the file before it yields the first message
                reader = NonSeekingReader(stream, decoder_factories=[DecoderFactory()])
                if decode:
                    records = ((s, c, m, d) for s, c, m, d in reader.iter_decoded_messages(
                        topics=wanted, log_time_order=False))
                else:
                    records = ((s, c, m, m.data)
                               for s, c, m in reader.iter_messages(topics=wanted, log_time_order=False))
                for schema, channel, msg, payload in records:
                    yield BagMessage(channel.topic, schema.name if schema else "", msg.log_time, payload)
                    count += 1
                    read_here += 1
        except BagError:
            raise
        except Exception as exc:  # the mcap readers raise many types for damaged files
            raise BagError(f"{path}: bag is truncated or corrupt after {read_here} messages of this file "
                           f"({count} in all; {type(exc).__name__}: {exc})", count) from exc


def topic_types(bag: Path) -> Dict[str, str]:
    """Topic name -> ROS type of every channel in the bag (all files of a split bag)."""
    types: Dict[str, str] = {}
    for path in mcap_paths(bag):
        try:
            with open(path, "rb") as stream:
                summary = make_reader(stream).get_summary()
        except Exception as exc:
            raise BagError(f"{path}: cannot read the bag summary ({type(exc).__name__}: {exc})") from exc
        if summary is not None:
            types.update({ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()})
    return types


@dataclass
class _TopicStats:
    datatype: str
    count: int = 0


@dataclass
class BagWriter:
    """Write a rosbag2 bag folder (metadata.yaml + NAME_0.mcap) or, with ``bare=True``, a single .mcap."""

    path: Path
    bare: bool = False
    _topics: Dict[str, _TopicStats] = field(default_factory=dict)
    _schemas: Dict[str, Any] = field(default_factory=dict)
    _times: list = field(default_factory=list)

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        if self.bare:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.file = self.path
        else:
            if self.path.exists() and any(self.path.iterdir()):
                raise BagError(f"{self.path}: output bag folder exists and is not empty")
            self.path.mkdir(parents=True, exist_ok=True)
            self.file = self.path / f"{self.path.name}_0.mcap"
        self._stream = open(self.file, "wb")
        self._writer = Writer(self._stream)

    def write(self, topic: str, datatype: str, message: Dict[str, Any], log_time_ns: int) -> None:
        """Append one message (a dict of the type's fields) at ``log_time_ns``."""
        name = ros_type_name(datatype)
        if name not in self._schemas:
            self._schemas[name] = self._writer.register_msgdef(name, schema_text(name))
        stats = self._topics.setdefault(topic, _TopicStats(name))
        if stats.datatype != name:
            raise BagError(f"topic {topic} already carries {stats.datatype}, not {name}")
        self._writer.write_message(topic, self._schemas[name], message, log_time=int(log_time_ns))
        stats.count += 1
        self._times.append(int(log_time_ns))

    def close(self) -> None:
        """Finish the MCAP file and, for a bag folder, write metadata.yaml."""
        self._writer.finish()
        self._stream.close()
        if not self.bare:
            (self.path / "metadata.yaml").write_text(yaml.safe_dump(self._metadata(), sort_keys=False))

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _metadata(self) -> Dict[str, Any]:
        start = min(self._times) if self._times else 0
        duration = (max(self._times) - start) if self._times else 0
        total = sum(s.count for s in self._topics.values())
        topics = [{
            "topic_metadata": {"name": name, "type": s.datatype, "serialization_format": "cdr",
                               "offered_qos_profiles": "", "type_description_hash": ""},
            "message_count": s.count,
        } for name, s in self._topics.items()]
        return {"rosbag2_bagfile_information": {
            "version": 9,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": topics,
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.file.name],
            "files": [{"path": self.file.name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": total}],
            "custom_data": {},
            "ros_distro": "jazzy",
        }}


def stamp_to_ns(stamp: Any) -> int:
    """Nanoseconds of a builtin_interfaces/Time (decoded object or dict)."""
    if isinstance(stamp, dict):
        return int(stamp["sec"]) * 1_000_000_000 + int(stamp["nanosec"])
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Dict[str, int]:
    """builtin_interfaces/Time fields of a nanosecond timestamp."""
    return {"sec": int(ns // 1_000_000_000), "nanosec": int(ns % 1_000_000_000)}


def header(ns: int, frame_id: str) -> Dict[str, Any]:
    """std_msgs/Header fields."""
    return {"stamp": ns_to_stamp(ns), "frame_id": frame_id}


def pose_stamped(ns: int, frame_id: str, position: Iterable[float], quaternion_wxyz: Sequence[float]) -> Dict:
    """geometry_msgs/PoseStamped fields from a position and a (w, x, y, z) quaternion (mapped by name)."""
    x, y, z = (float(v) for v in position)
    w, qx, qy, qz = (float(v) for v in quaternion_wxyz)
    return {"header": header(ns, frame_id),
            "pose": {"position": {"x": x, "y": y, "z": z},
                     "orientation": {"x": qx, "y": qy, "z": qz, "w": w}}}


def pose_of_message(message: Any) -> Tuple[Tuple[float, float, float], Tuple[float, float, float, float]]:
    """(position, (w, x, y, z)) of a decoded PoseStamped, PoseWithCovarianceStamped or Odometry."""
    pose = message.pose
    if hasattr(pose, "pose"):  # PoseWithCovariance inside PoseWithCovarianceStamped / Odometry
        pose = pose.pose
    p, q = pose.position, pose.orientation
    return (p.x, p.y, p.z), (q.w, q.x, q.y, q.z)
