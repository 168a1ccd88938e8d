"""``eposenet-synth OUT --format 7scenes|mcap``: write the synthetic scene in a standard format.

``7scenes`` makes OUT a 7-Scenes scene folder (training trajectories in
seq-01, test trajectories in seq-02). ``mcap`` writes two rosbag2 bag folders,
OUT/train and OUT/test, each with /camera/image_raw (sensor_msgs/Image, rgb8),
/camera/camera_info (CameraInfo) and /ground_truth/pose (PoseStamped in frame
``map``) at 10 Hz, so every loader is exercised by our own data.
"""
from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import List, Optional

import cv2
import numpy as np
from tqdm import tqdm

from .. import geometry
from ..data.bags import BagWriter, header, pose_stamped
from .common import add_dataset_arguments, dataset_options, run_cli
from ..data.datasets.synthetic import SyntheticDataset
from ..data.image_codec import encode_image
from ..data.synthetic_scene import Intrinsics

LOG = logging.getLogger("eposenet.synth")
IMAGE_TOPIC = "/camera/image_raw"
CAMERA_INFO_TOPIC = "/camera/camera_info"
POSE_TOPIC = "/ground_truth/pose"
FRAME_PERIOD_NS = 100_000_000  # 10 Hz
START_NS = 1_700_000_000 * 1_000_000_000
CAMERA_FRAME = "camera_optical_frame"


def camera_info(ns: int, k: Intrinsics) -> dict:
    """sensor_msgs/CameraInfo fields of an undistorted pinhole camera."""
    return {"header": header(ns, CAMERA_FRAME), "height": k.height, "width": k.width,
            "distortion_model": "plumb_bob", "d": [0.0] * 5,
            "k": [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
            "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            "p": [k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            "binning_x": 0, "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}}


def write_7scenes(out: Path, train: SyntheticDataset, test: SyntheticDataset, quiet: bool) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "TrainSplit.txt").write_text("sequence1\n")
    (out / "TestSplit.txt").write_text("sequence2\n")
    for name, dataset in (("seq-01", train), ("seq-02", test)):
        folder = out / name
        folder.mkdir(exist_ok=True)
        for i in tqdm(range(len(dataset)), desc=name, disable=quiet, leave=False):
            frame = dataset[i]
            cv2.imwrite(str(folder / f"frame-{i:06d}.color.png"), cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR))
            np.savetxt(folder / f"frame-{i:06d}.pose.txt", geometry.pose_to_matrix(frame.position, frame.quaternion),
                       fmt="%.9f")


def write_bag(out: Path, dataset: SyntheticDataset, quiet: bool) -> None:
    k = dataset.spec.intrinsics
    with BagWriter(out) as writer:
        for i in tqdm(range(len(dataset)), desc=out.name, disable=quiet, leave=False):
            frame = dataset[i]
            ns = START_NS + i * FRAME_PERIOD_NS
            image = {"header": header(ns, CAMERA_FRAME), "height": k.height, "width": k.width,
                     "encoding": "rgb8", "is_bigendian": 0, "step": 3 * k.width, "data": encode_image(frame.image)}
            writer.write(IMAGE_TOPIC, "sensor_msgs/Image", image, ns)
            writer.write(CAMERA_INFO_TOPIC, "sensor_msgs/CameraInfo", camera_info(ns, k), ns)
            writer.write(POSE_TOPIC, "geometry_msgs/PoseStamped",
                         pose_stamped(ns, "map", frame.position, frame.quaternion), ns)


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="eposenet-synth", description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path, help="output folder")
    parser.add_argument("--format", choices=["7scenes", "mcap"], default="mcap")
    parser.add_argument("--quiet", action="store_true")
    add_dataset_arguments(parser)
    args = parser.parse_args(argv)
    if args.out.exists() and any(args.out.iterdir()):
        raise ValueError(f"{args.out} exists and is not empty")
    spec = dataset_options(args).synthetic
    train, test = SyntheticDataset(spec, "train"), SyntheticDataset(spec, "test")
    if args.format == "7scenes":
        write_7scenes(args.out, train, test, args.quiet)
    else:
        write_bag(args.out / "train", train, args.quiet)
        write_bag(args.out / "test", test, args.quiet)
    print(f"wrote {len(train)} training and {len(test)} test frames ({spec.width}x{spec.height}) "
          f"as {args.format} to {args.out}")
    return 0


def cli(argv: Optional[List[str]] = None) -> int:
    return run_cli("eposenet-synth", main, argv)


if __name__ == "__main__":
    raise SystemExit(cli())
