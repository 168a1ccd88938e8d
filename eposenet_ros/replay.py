"""``replay BAG --image-topic T [--gt-topic G] --out OUT [--offline | --live]``: a bag through the localizer.

``--offline`` runs the node's own inference path (PoseEstimator) on every
frame in-process, as fast as the machine allows. ``--live`` publishes the
frames over DDS to a running localizer (or one started with ``--model``),
paced by the bag's log times scaled by ``--rate``, and records what it
publishes. OUT is a rosbag2 bag folder (metadata.yaml + OUT_0.mcap) with the
estimates on /eposenet/pose and, with ``--gt-topic``, the recorded ground truth
on /eposenet/ground_truth and the ground truth interpolated at each estimate's
image stamp on /eposenet/ground_truth_at_image (what evo pairs the estimates
with). With ground truth the error table is printed and summary.json,
errors.csv, trajectory.png, error_cdf.png, estimate.tum and ground_truth.tum
are written beside OUT (in its parent folder).
"""
from __future__ import annotations

import argparse
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, List, Optional, Tuple

import numpy as np

from eposenet_core.data.bags import BagError, BagMessage, BagWriter, pose_of_message, pose_stamped, read_messages
from eposenet_core.data.bags import stamp_to_ns, topic_types
from eposenet_core.commands.common import run_cli
from eposenet_core.data.datasets.bag import POSE_TYPES, message_stamp_ns
from eposenet_core.evaluation.metrics import PoseErrors, format_table, mean_pose_errors
from eposenet_core.data.pose_matching import MatchedPoses, match_poses
from eposenet_core.evaluation.reports import write_report

from .replay_errors import ReplayError

ESTIMATE_TOPIC = "/eposenet/pose"
GROUND_TRUTH_TOPIC = "/eposenet/ground_truth"
GROUND_TRUTH_AT_IMAGE_TOPIC = "/eposenet/ground_truth_at_image"
IMAGE_TYPES = {"sensor_msgs/msg/Image": False, "sensor_msgs/msg/CompressedImage": True}
LOG = logging.getLogger("eposenet.replay")


@dataclass
class Estimates:
    """Pose estimates by input frame, plus how the replay went."""

    stamps_ns: List[int] = field(default_factory=list)
    positions: List[np.ndarray] = field(default_factory=list)
    quaternions: List[np.ndarray] = field(default_factory=list)
    log_times_ns: List[int] = field(default_factory=list)
    sent: int = 0
    rejected: int = 0


@dataclass
class BagContents:
    frames: List[BagMessage]
    ground_truth: List[Tuple[int, Tuple, Tuple]]
    error: Optional[BagError] = None


def ground_truth_poses(bag: Path, topic: str) -> Iterator[Tuple[int, Tuple, Tuple]]:
    """(stamp ns, position, (w, x, y, z)) of every message on a pose topic."""
    for item in read_messages(bag, [topic]):
        yield (message_stamp_ns(item.message, item.log_time_ns), *pose_of_message(item.message))


def read_bag(bag: Path, image_topic: str, gt_topic: Optional[str], raw_frames: bool) -> BagContents:
    """Frames (decoded, or raw CDR to republish as they are) and ground truth; a damaged bag keeps
    what was read before the damage and records the error."""
    types = topic_types(bag)
    if image_topic not in types:
        raise BagError(f"{bag}: image topic '{image_topic}' is not in the bag (topics: {', '.join(sorted(types))})")
    if types[image_topic] not in IMAGE_TYPES:
        raise BagError(f"{image_topic} has type {types[image_topic]}, not Image or CompressedImage")
    if gt_topic is not None and types.get(gt_topic) not in POSE_TYPES:
        raise BagError(f"{bag}: ground-truth topic '{gt_topic}' is missing or not a pose type")
    contents = BagContents([], [])
    try:
        contents.frames.extend(read_messages(bag, [image_topic], decode=not raw_frames))
        if gt_topic:
            contents.ground_truth.extend(ground_truth_poses(bag, gt_topic))
    except BagError as exc:
        contents.error = exc
    contents.frames.sort(key=lambda m: m.log_time_ns)
    return contents


def replay_offline(frames: List[BagMessage], model: Path, compressed: bool,
                   allow_torchscript: bool = False) -> Estimates:
    from .pose_estimator import PoseEstimator, RejectedFrame

    estimator = PoseEstimator(model, allow_torchscript=allow_torchscript)
    out = Estimates()
    for i, frame in enumerate(frames):
        out.sent += 1
        stamp = message_stamp_ns(frame.message, frame.log_time_ns)
        try:
            estimate = estimator.estimate_message(frame.message, compressed)
        except RejectedFrame as exc:
            out.rejected += 1
            LOG.warning("frame %d (stamp %d) rejected: %s", i, stamp, exc)
            continue
        out.stamps_ns.append(stamp)
        out.positions.append(estimate.position)
        out.quaternions.append(estimate.quaternion)
        out.log_times_ns.append(frame.log_time_ns)
        if (i + 1) % 100 == 0:
            LOG.info("localized %d/%d frames", i + 1, len(frames))
    return out


def replay_live_mode(frames: List[BagMessage], args: argparse.Namespace, compressed: bool) -> Estimates:
    from .live_replay import replay_live

    answers, sent_stamps = replay_live(frames, args.image_topic, compressed, args.pose_topic, args.rate,
                                       args.model, log=LOG.info, allow_torchscript=args.allow_torchscript)
    out = Estimates(sent=len(frames))
    for pose, received_ns in sorted(answers, key=lambda a: stamp_to_ns(a[0].header.stamp)):
        stamp = stamp_to_ns(pose.header.stamp)
        if stamp not in sent_stamps:
            continue
        p, o = pose.pose.position, pose.pose.orientation
        out.stamps_ns.append(stamp)
        out.positions.append(np.array([p.x, p.y, p.z]))
        out.quaternions.append(np.array([o.w, o.x, o.y, o.z]))
        out.log_times_ns.append(received_ns)
    return out


def match_ground_truth(estimates: Estimates, ground_truth, max_gap_s: float) -> Optional[MatchedPoses]:
    """The ground truth at each estimate's image stamp (linear / slerp between the bracketing poses)."""
    if not ground_truth or not estimates.stamps_ns:
        return None
    gt_stamps = np.array([g[0] for g in ground_truth])
    gt_pos = np.array([g[1] for g in ground_truth])
    gt_quat = np.array([g[2] for g in ground_truth])
    return match_poses(gt_stamps, gt_pos, gt_quat, np.array(estimates.stamps_ns), int(max_gap_s * 1e9))


def write_output_bag(out: Path, estimates: Estimates, ground_truth, match: Optional[MatchedPoses]) -> None:
    with BagWriter(out) as writer:
        for stamp, p, q, log_ns in zip(estimates.stamps_ns, estimates.positions, estimates.quaternions,
                                       estimates.log_times_ns):
            writer.write(ESTIMATE_TOPIC, "geometry_msgs/PoseStamped", pose_stamped(stamp, "map", p, q), log_ns)
        for stamp, p, q in ground_truth:
            writer.write(GROUND_TRUTH_TOPIC, "geometry_msgs/PoseStamped", pose_stamped(stamp, "map", p, q), stamp)
        if match is not None:
            stamps = np.array(estimates.stamps_ns)[match.matched]
            logs = np.array(estimates.log_times_ns)[match.matched]
            for stamp, log_ns, p, q in zip(stamps, logs, match.positions, match.quaternions):
                writer.write(GROUND_TRUTH_AT_IMAGE_TOPIC, "geometry_msgs/PoseStamped",
                             pose_stamped(int(stamp), "map", p, q), int(log_ns))


def report(args: argparse.Namespace, estimates: Estimates, match: Optional[MatchedPoses]) -> Optional[dict]:
    """The error table of the estimates against their matched ground truth, printed, and the report files."""
    if match is None:
        return None
    positions = np.array(estimates.positions)[match.matched]
    quats = np.array(estimates.quaternions)[match.matched]
    errors = PoseErrors.between(positions, quats, match.positions, match.quaternions)
    rows = [("E-PoseNet", errors.summary())]
    if args.mean_pose_from is not None:
        train = list(ground_truth_poses(args.mean_pose_from, args.gt_topic))
        train_pos = np.array([g[1] for g in train])
        train_quat = np.array([g[2] for g in train])
        rows.append(("mean training pose", mean_pose_errors(train_pos, train_quat, match.positions,
                                                            match.quaternions).summary()))
    summary = dict(rows[0][1])
    summary.update({"frames_sent": estimates.sent, "frames_localized": len(estimates.stamps_ns),
                    "frames_dropped": estimates.sent - len(estimates.stamps_ns) - estimates.rejected,
                    "frames_rejected": estimates.rejected, "mode": "live" if args.live else "offline"})
    if len(rows) > 1:
        summary["mean_pose_baseline"] = rows[1][1]
    report_dir = args.out.parent
    write_report(report_dir, errors, positions, match.positions, summary,
                 np.array(estimates.stamps_ns)[match.matched], title=f"replay of {args.bag.name}",
                 quaternions=quats, quaternions_gt=match.quaternions)
    print(format_table(rows))
    return summary


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="replay", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("bag", type=Path, help="rosbag2 bag folder or bare .mcap")
    parser.add_argument("--image-topic", required=True, help="Image or CompressedImage topic in the bag")
    parser.add_argument("--gt-topic", help="ground-truth pose topic in the bag (enables the error report)")
    parser.add_argument("--out", type=Path, required=True, help="output bag folder (must not exist or be empty)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--offline", action="store_true", help="in-process inference on every frame (default)")
    mode.add_argument("--live", action="store_true", help="publish to a localizer over DDS")
    parser.add_argument("--model", type=Path, help="model for --offline (required) or a localizer to start (--live)")
    parser.add_argument("--allow-torchscript", action="store_true",
                        help="also load TorchScript models; they are code, so only for files you trust")
    parser.add_argument("--rate", type=float, default=1.0, help="--live playback speed factor")
    parser.add_argument("--pose-topic", default="/pose", help="--live: the topic the localizer publishes")
    parser.add_argument("--max-gap", type=float, default=0.05, help="seconds allowed between an estimate and "
                        "the ground truth it is compared with")
    parser.add_argument("--mean-pose-from", type=Path, metavar="TRAIN_BAG",
                        help="add the mean-pose baseline of this training bag's ground truth to the table")
    args = parser.parse_args(argv)
    if not args.live and args.model is None:
        parser.error("--offline needs --model")
    if args.rate <= 0:
        parser.error("--rate must be > 0")
    if args.out.exists() and any(args.out.iterdir()):
        raise ValueError(f"{args.out} exists and is not empty")
    contents = read_bag(args.bag, args.image_topic, args.gt_topic, raw_frames=args.live)
    if contents.error is not None:
        LOG.error("%s; replaying the %d frames read before it", contents.error, len(contents.frames))
    if not contents.frames:
        raise BagError(f"{args.bag}: no frames on {args.image_topic}")
    compressed = IMAGE_TYPES[topic_types(args.bag)[args.image_topic]]
    LOG.info("%s: %d frames%s", args.bag, len(contents.frames),
             f", {len(contents.ground_truth)} ground-truth poses" if args.gt_topic else "")
    if args.live:
        estimates = replay_live_mode(contents.frames, args, compressed)
    else:
        estimates = replay_offline(contents.frames, args.model, compressed, args.allow_torchscript)
    match = match_ground_truth(estimates, contents.ground_truth, args.max_gap)
    write_output_bag(args.out, estimates, contents.ground_truth, match)
    dropped = estimates.sent - len(estimates.stamps_ns) - estimates.rejected
    print(f"sent {estimates.sent} frames, localized {len(estimates.stamps_ns)}, dropped {dropped}, "
          f"rejected {estimates.rejected}; estimates in {args.out} ({ESTIMATE_TOPIC})")
    summary = report(args, estimates, match)
    if summary is not None:
        print(f"wrote {args.out.parent / 'summary.json'}, errors.csv, trajectory.png, error_cdf.png, estimate.tum "
              "and ground_truth.tum")
    return 1 if contents.error is not None else 0


def cli(argv: Optional[List[str]] = None) -> int:
    return run_cli("replay", main, argv, extra_errors=(ReplayError,))


if __name__ == "__main__":
    raise SystemExit(cli())
