"""``eposenet-synth OUT``: write a synthetic recording as a 7-Scenes scene folder or as rosbag2 MCAP bags.

Without ``--world`` it writes the built-in synthetic room, the fast world of the unit tests, at 10 Hz.
With ``--world room|apartment|corridor|hall`` it renders a camera-like world with pyrender through a
camera model (lens distortion, auto-exposure, sensor noise, motion blur; docs/worlds.md): the mapping
recording as the training split and the test route under ``--condition`` as the test split; with
``--splits validation``, a second walk through the mapped places to train with ``--val-data``.

``7scenes`` makes OUT a 7-Scenes scene folder (training recording in seq-01, test in seq-02, a validation
walk in seq-03 as the training split of a folder of its own; colour, depth in millimetres where the world
has it, 4x4 camera-to-world pose) with ``camera_info.yaml`` beside it. ``mcap`` writes the bag folders
OUT/train, OUT/test (and OUT/validation), each with /camera/image_raw (sensor_msgs/Image, rgb8; with
``--compressed`` /camera/image_raw/compressed, JPEG CompressedImage), /camera/camera_info (CameraInfo) and
/ground_truth/pose (PoseStamped in frame ``map``); with ``--depth`` also the rendered depth registered to the
colour image (16UC1 millimetres).
"""
from __future__ import annotations

import argparse
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, Iterator, List, Optional

import cv2
import numpy as np
import yaml
from tqdm import tqdm

from .. import geometry
from ..data.bags import BagWriter, header, pose_stamped
from ..data.camera_world.camera import camera_info_fields, jpeg
from ..data.camera_world.recording import SPLITS, RecordingSpec, frame_times, record
from ..data.camera_world.worlds import CONDITIONS, WORLDS
from ..data.datasets.synthetic import SyntheticDataset
from ..data.datasets.seven_scenes import INVALID_DEPTH_MM
from ..data.image_codec import encode_image
from .common import add_dataset_arguments, dataset_options, run_cli

LOG = logging.getLogger("eposenet.synth")
IMAGE_TOPIC = "/camera/image_raw"
COMPRESSED_TOPIC = "/camera/image_raw/compressed"
CAMERA_INFO_TOPIC = "/camera/camera_info"
DEPTH_TOPIC = "/camera/aligned_depth_to_color/image_raw"  # where a RealSense publishes depth registered to colour
POSE_TOPIC = "/ground_truth/pose"
FRAME_PERIOD_NS = 100_000_000  # the built-in room: 10 Hz
START_NS = 1_700_000_000 * 1_000_000_000
CAMERA_FRAME = "camera_optical_frame"
JPEG_QUALITY = 85
# the output folder and bag of each recording
# the validation recording is the training split of a folder of its own: --val-data reads OTHER's training split
SPLIT_FOLDERS = {"mapping": ("seq-01", "sequence1", "TrainSplit.txt", "train"),
                 "test": ("seq-02", "sequence2", "TestSplit.txt", "test"),
                 "validation": ("seq-03", "sequence3", "TrainSplit.txt", "validation")}
DEFAULT_SPLITS = ["mapping", "test"]


@dataclass
class OutputFrame:
    """What the writers take of a frame, from either world."""

    stamp_ns: int
    image: np.ndarray
    depth: Optional[np.ndarray]
    position: np.ndarray
    quaternion: np.ndarray


@dataclass
class Recording:
    """A split to write: how many frames, the camera's CameraInfo fields, and the frames on demand."""

    split: str
    count: int
    camera_info: Dict
    frames: Callable[[], Iterator[OutputFrame]]


def camera_info(ns: int, fields: Dict) -> Dict:
    """A stamped CameraInfo message."""
    return {"header": header(ns, CAMERA_FRAME), **fields}


def calibration_yaml(fields: Dict, name: str) -> str:
    """camera_calibration's YAML (what camera_info_manager reads) for CameraInfo fields."""
    def matrix(rows: int, cols: int, data: List[float]) -> Dict:
        return {"rows": rows, "cols": cols, "data": [float(v) for v in data]}
    return yaml.safe_dump({"image_width": fields["width"], "image_height": fields["height"], "camera_name": name,
                           "camera_matrix": matrix(3, 3, fields["k"]),
                           "distortion_model": fields["distortion_model"],
                           "distortion_coefficients": matrix(1, len(fields["d"]), fields["d"]),
                           "rectification_matrix": matrix(3, 3, fields["r"]),
                           "projection_matrix": matrix(3, 4, fields["p"])}, sort_keys=False)


def builtin_recordings(args: argparse.Namespace) -> List[Recording]:
    """The built-in room's training and test trajectories."""
    spec = dataset_options(args).synthetic
    k = spec.intrinsics
    info = camera_info_fields(k.width, k.height, k.fx, k.fy, k.cx, k.cy)
    out = []
    for split, name in (("mapping", "train"), ("test", "test")):
        dataset = SyntheticDataset(spec, name)

        def frames(dataset=dataset) -> Iterator[OutputFrame]:
            for i in range(len(dataset)):
                frame = dataset[i]
                yield OutputFrame(START_NS + i * FRAME_PERIOD_NS, frame.image, None, frame.position,
                                  frame.quaternion)
        out.append(Recording(split, len(dataset), info, frames))
    return out


def world_recordings(args: argparse.Namespace) -> List[Recording]:
    """The camera-like world's recordings of ``--splits``: the test route under the condition, the others on the
    mapping day."""
    out = []
    for split in args.splits:
        spec = RecordingSpec(args.world, split, args.condition if split == "test" else "same", args.scene_seed,
                             args.rate, args.width, shadows=args.shadows, motion_blur=args.motion_blur)
        count = len(frame_times(spec))
        if args.max_frames:
            count = min(count, args.max_frames)

        def frames(spec=spec, count=count) -> Iterator[OutputFrame]:
            for frame in record(spec, limit=count):
                yield OutputFrame(frame.stamp_ns, frame.image, frame.depth, frame.position, frame.quaternion)
        out.append(Recording(split, count, spec.camera.camera_info(), frames))
    return out


def write_7scenes(out: Path, recordings: List[Recording], quiet: bool) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "camera_info.yaml").write_text(calibration_yaml(recordings[0].camera_info, CAMERA_FRAME))
    for recording in recordings:
        folder_name, sequence, split_file, _ = SPLIT_FOLDERS[recording.split]
        (out / split_file).write_text(sequence + "\n")
        folder = out / folder_name
        folder.mkdir(exist_ok=True)
        for i, frame in enumerate(tqdm(recording.frames(), total=recording.count, desc=folder_name, disable=quiet,
                                       leave=False)):
            stem = folder / f"frame-{i:06d}"
            cv2.imwrite(f"{stem}.color.png", cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR))
            if frame.depth is not None:
                millimetres = np.where(frame.depth > 0, np.round(frame.depth * 1000.0), INVALID_DEPTH_MM)
                cv2.imwrite(f"{stem}.depth.png", np.clip(millimetres, 0, INVALID_DEPTH_MM).astype(np.uint16))
            np.savetxt(f"{stem}.pose.txt", geometry.pose_to_matrix(frame.position, frame.quaternion), fmt="%.9f")


def depth_message(ns: int, depth: np.ndarray) -> Dict:
    """A 16UC1 depth Image in millimetres (0 where there is none), stamped like its colour frame."""
    millimetres = np.where(depth > 0, np.round(depth * 1000.0), 0)
    raw = np.clip(millimetres, 0, np.iinfo(np.uint16).max - 1).astype("<u2")
    h, w = raw.shape
    return {"header": header(ns, CAMERA_FRAME), "height": h, "width": w, "encoding": "16UC1", "is_bigendian": 0,
            "step": 2 * w, "data": raw.tobytes()}


def write_bag(out: Path, recording: Recording, compressed: bool, quiet: bool, depth: bool = False) -> None:
    info = recording.camera_info
    with BagWriter(out) as writer:
        for frame in tqdm(recording.frames(), total=recording.count, desc=out.name, disable=quiet, leave=False):
            ns = frame.stamp_ns
            if depth and frame.depth is not None:
                writer.write(DEPTH_TOPIC, "sensor_msgs/Image", depth_message(ns, frame.depth), ns)
            if compressed:
                writer.write(COMPRESSED_TOPIC, "sensor_msgs/CompressedImage",
                             {"header": header(ns, CAMERA_FRAME), "format": "rgb8; jpeg compressed bgr8",
                              "data": jpeg(frame.image, JPEG_QUALITY)}, ns)
            else:
                h, w = frame.image.shape[:2]
                writer.write(IMAGE_TOPIC, "sensor_msgs/Image",
                             {"header": header(ns, CAMERA_FRAME), "height": h, "width": w, "encoding": "rgb8",
                              "is_bigendian": 0, "step": 3 * w, "data": encode_image(frame.image)}, ns)
            writer.write(CAMERA_INFO_TOPIC, "sensor_msgs/CameraInfo", camera_info(ns, info), ns)
            writer.write(POSE_TOPIC, "geometry_msgs/PoseStamped",
                         pose_stamped(ns, "map", frame.position, frame.quaternion), ns)


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="eposenet-synth", description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path, help="output folder")
    parser.add_argument("--format", choices=["7scenes", "mcap"], default="mcap")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    worlds = parser.add_argument_group("camera-like worlds (docs/worlds.md)")
    worlds.add_argument("--world", choices=WORLDS, help="render this world instead of the built-in room")
    worlds.add_argument("--condition", choices=CONDITIONS, default="same",
                        help="what differs on the test recording (default: same)")
    worlds.add_argument("--splits", nargs="+", choices=SPLITS, default=DEFAULT_SPLITS,
                        help="which recordings to write (default: mapping and test; validation, a second walk on "
                        "the mapping day for --val-data, goes to a 7-Scenes folder of its own)")
    worlds.add_argument("--rate", type=float, default=30.0, metavar="HZ", help="frame rate (default 30 Hz)")
    worlds.add_argument("--width", type=int, default=640,
                        help="image width; height and intrinsics scale with it (default 640x480)")
    worlds.add_argument("--max-frames", type=int, default=0, metavar="N",
                        help="write only the first N frames of each recording")
    worlds.add_argument("--compressed", action="store_true", help="bags carry JPEG CompressedImage")
    worlds.add_argument("--depth", action="store_true",
                        help=f"bags also carry the rendered depth on {DEPTH_TOPIC} (16UC1, millimetres); 7-Scenes "
                        "folders always do")
    worlds.add_argument("--no-shadows", dest="shadows", action="store_false",
                        help="no shadow map (about twice as fast)")
    worlds.add_argument("--no-motion-blur", dest="motion_blur", action="store_false",
                        help="one render per frame instead of sub-frames over the shutter")
    add_dataset_arguments(parser)
    args = parser.parse_args(argv)
    if args.out.exists() and any(args.out.iterdir()):
        raise ValueError(f"{args.out} exists and is not empty")
    if args.max_frames < 0:
        raise ValueError("--max-frames must be >= 0")
    args.splits = list(dict.fromkeys(args.splits))
    world_only = (args.condition != "same", args.compressed, sorted(args.splits) != sorted(DEFAULT_SPLITS),
                  args.rate != 30.0, args.width != 640, args.max_frames != 0, not args.shadows, not args.motion_blur,
                  args.depth)
    if args.world is None and any(world_only):
        raise ValueError("--condition, --splits, --rate, --width, --max-frames, --compressed, --no-shadows, "
                         "--no-motion-blur and --depth need --world")
    if args.condition != "same" and "test" not in args.splits:
        raise ValueError(f"--condition {args.condition} names the test recording, which --splits leaves out")
    if args.format == "7scenes" and {"mapping", "validation"} <= set(args.splits):
        raise ValueError("a 7-Scenes folder holds one training split: write the validation recording to a folder of "
                         "its own (--splits validation)")
    recordings = world_recordings(args) if args.world else builtin_recordings(args)
    if args.format == "7scenes":
        write_7scenes(args.out, recordings, args.quiet)
    else:
        for recording in recordings:
            write_bag(args.out / SPLIT_FOLDERS[recording.split][3], recording, args.compressed, args.quiet,
                      args.depth)
    info = recordings[0].camera_info
    counts = " and ".join(f"{r.count} {r.split}" for r in recordings)
    source = f"world '{args.world}' ({args.condition})" if args.world else "the built-in room"
    print(f"wrote {counts} frames of {source} ({info['width']}x{info['height']}) as {args.format} to {args.out}")
    return 0


def cli(argv: Optional[List[str]] = None) -> int:
    from ..data.camera_world.renderer import RendererUnavailable

    return run_cli("eposenet-synth", main, argv, extra_errors=(RendererUnavailable,))


if __name__ == "__main__":
    raise SystemExit(cli())
