"""Pieces every eposenet command shares: dataset options and one-line errors for bad input."""
from __future__ import annotations

import argparse
import logging
import sys
from typing import Callable, List, Optional, Tuple

from ..data.bags import BagError
from ..runtime.vocabulary import CheckpointError
from ..data.datasets import DatasetOptions
from ..data.image_codec import ImageDecodeError
from ..data.synthetic_scene import SyntheticSpec

USER_ERRORS = (BagError, CheckpointError, ImageDecodeError, FileNotFoundError, NotADirectoryError,
               ValueError, FloatingPointError)


def add_dataset_arguments(parser: argparse.ArgumentParser) -> None:
    """Options for bags (topics, pairing gap) and for the synthetic scene."""
    bags = parser.add_argument_group("rosbag2 MCAP bags")
    bags.add_argument("--image-topic", help="image topic (sensor_msgs/Image or CompressedImage); "
                      "default: the bag's only image topic")
    bags.add_argument("--pose-topic", help="ground-truth topic (PoseStamped, PoseWithCovarianceStamped or "
                      "Odometry); default: the bag's only pose topic")
    bags.add_argument("--pose-tf", nargs=2, metavar=("WORLD", "CHILD"),
                      help="take the ground truth from /tf and /tf_static instead of a pose topic: the pose of CHILD "
                      "in WORLD, chained through the frames between (a motion-capture body, say; with "
                      "--camera-mounting when CHILD is not the camera)")
    bags.add_argument("--max-gap", type=float, default=0.1, metavar="SECONDS",
                      help="drop images farther than this from any ground-truth pose (default 0.1 s)")
    bags.add_argument("--camera-mounting", type=float, nargs=7, metavar=("X", "Y", "Z", "QX", "QY", "QZ", "QW"),
                      help="the ground truth is the robot base's (or a mocap body's) pose: the camera's pose in "
                      "that frame, as the node's camera_mounting parameter; the model then learns the camera pose")
    synth = parser.add_argument_group("synthetic scene (used when no DATA is given)")
    synth.add_argument("--scene-seed", type=int, default=SyntheticSpec.seed, help="seed of the room and its textures")
    synth.add_argument("--synthetic-size", type=int, nargs=2, default=[SyntheticSpec.width, SyntheticSpec.height],
                       metavar=("W", "H"), help="rendered image size in pixels")
    synth.add_argument("--train-frames", type=int, default=SyntheticSpec.train_frames, help="synthetic training frames")
    synth.add_argument("--test-frames", type=int, default=SyntheticSpec.test_frames, help="synthetic test frames")
    synth.add_argument("--train-roll", type=float, default=SyntheticSpec.train_roll_deg, metavar="DEG",
                       help="camera roll range of the training trajectories, +/- degrees")
    synth.add_argument("--test-roll", type=float, default=SyntheticSpec.test_roll_deg, metavar="DEG",
                       help="camera roll range of the test trajectories, +/- degrees")


def dataset_options(args: argparse.Namespace) -> DatasetOptions:
    """DatasetOptions from the parsed options of :func:`add_dataset_arguments`."""
    if args.max_gap < 0:
        raise ValueError("--max-gap must be >= 0")
    if args.pose_tf and args.pose_topic:
        raise ValueError("give --pose-topic or --pose-tf, not both")
    spec = SyntheticSpec(seed=args.scene_seed, width=args.synthetic_size[0], height=args.synthetic_size[1],
                         train_frames=args.train_frames, test_frames=args.test_frames,
                         train_roll_deg=args.train_roll, test_roll_deg=args.test_roll)
    return DatasetOptions(args.image_topic, args.pose_topic, args.max_gap, spec,
                          args.camera_mounting, tuple(args.pose_tf) if args.pose_tf else None)


def run_cli(name: str, main: Callable[[Optional[List[str]]], int], argv: Optional[List[str]] = None,
            extra_errors: Tuple[type, ...] = ()) -> int:
    """Run ``main``; bad input ends with one readable line on stderr and exit code 2, not a traceback."""
    logging.basicConfig(level=logging.INFO, format=f"{name}: %(message)s")
    try:
        return main(argv)
    except USER_ERRORS + tuple(extra_errors) as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return 130
