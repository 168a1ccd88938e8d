"""Benchmark: how real the camera-like worlds look, and how fast they render.

Image statistics of rendered frames beside real photographs (scikit-image's bundled ones) and, for
contrast, the built-in room that every earlier figure came from:

- the slope of the radially averaged power spectrum of a 640-px-wide grey frame under a Hann window,
  fitted in log-log over wavelengths of 4 to 64 pixels (photographs fall near -3, blurrier or flatter
  images more steeply);
- the distribution of gradient magnitudes (Sobel, grey in [0, 1]): median, 90th and 99th percentile, and
  the share of nearly flat pixels (below 0.02);
- OpenCV SIFT keypoints per 640x480 frame.

Each world's frames are spread evenly over its mapping recording at 640x480 (the default camera). Render
speed is frames per second over the first frames of each mapping recording, as ``eposenet-synth`` writes
them (shadows and motion blur on), and without shadows and motion blur, with the time a 2000-frame
recording takes at each. Writes bench/results/realism.json and its section of bench/RESULTS.md.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Dict, List

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import save_json  # noqa: E402
from results_md import command_line, machine, write_section  # noqa: E402

from eposenet_core.data.camera_world.recording import RecordingSpec, frame_times, record  # noqa: E402
from eposenet_core.data.camera_world.textures import photograph  # noqa: E402
from eposenet_core.data.camera_world.worlds import WORLDS  # noqa: E402
from eposenet_core.data.synthetic_scene import SyntheticSpec, scene_of, split_poses  # noqa: E402
from eposenet_core import geometry  # noqa: E402

WIDTH, HEIGHT = 640, 480
PHOTOS = ("astronaut", "chelsea", "coffee", "rocket", "camera", "stereo_motorcycle", "hubble_deep_field", "page")
FLAT = 0.02
RECORDING_FRAMES = 2000


def to_frame(image: np.ndarray) -> np.ndarray:
    """A grey float frame of 640x480: centre-cropped to 4:3, then resized (area when shrinking, cubic when
    enlarging, as an upscaled small render is)."""
    h, w = image.shape[:2]
    if w * 3 > h * 4:
        cw = h * 4 // 3
        image = image[:, (w - cw) // 2:(w - cw) // 2 + cw]
    else:
        ch = w * 3 // 4
        image = image[(h - ch) // 2:(h - ch) // 2 + ch]
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    shrinking = grey.shape[1] >= WIDTH
    return cv2.resize(grey, (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_CUBIC)


def spectrum_slope(grey: np.ndarray) -> float:
    """Log-log slope of the radially averaged power spectrum (Hann window), wavelengths 4 to 64 pixels."""
    x = grey.astype(np.float64) / 255.0
    x = x - x.mean()
    window = np.outer(np.hanning(x.shape[0]), np.hanning(x.shape[1]))
    power = np.abs(np.fft.fftshift(np.fft.fft2(x * window))) ** 2
    fy = np.fft.fftshift(np.fft.fftfreq(x.shape[0]))[:, None]
    fx = np.fft.fftshift(np.fft.fftfreq(x.shape[1]))[None, :]
    radius = np.hypot(fx, fy)
    edges = np.geomspace(1 / 64, 1 / 4, 17)
    centres, means = [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        ring = (radius >= lo) & (radius < hi)
        centres.append(np.sqrt(lo * hi))
        means.append(power[ring].mean())
    return float(np.polyfit(np.log(centres), np.log(means), 1)[0])


def gradient_stats(grey: np.ndarray) -> Dict[str, float]:
    x = grey.astype(np.float32) / 255.0
    magnitude = np.hypot(cv2.Sobel(x, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(x, cv2.CV_32F, 0, 1, ksize=3)) / 8.0
    p50, p90, p99 = np.percentile(magnitude, [50, 90, 99])
    return {"grad_p50": float(p50), "grad_p90": float(p90), "grad_p99": float(p99),
            "flat": float(np.mean(magnitude < FLAT))}


def keypoints(grey: np.ndarray, sift) -> int:
    return len(sift.detect(grey, None))


def statistics(frames: List[np.ndarray]) -> Dict[str, float]:
    """Each statistic's mean over frames (keypoints also as min and max)."""
    sift = cv2.SIFT_create()
    rows = [{"slope": spectrum_slope(g), **gradient_stats(g), "sift": keypoints(g, sift)} for g in frames]
    out = {key: float(np.mean([r[key] for r in rows])) for key in rows[0]}
    out["sift_min"] = float(min(r["sift"] for r in rows))
    out["sift_max"] = float(max(r["sift"] for r in rows))
    out["slope_min"] = float(min(r["slope"] for r in rows))
    out["slope_max"] = float(max(r["slope"] for r in rows))
    out["frames"] = len(rows)
    return out


def sparse_world_frames(world: str, count: int) -> List[np.ndarray]:
    """``count`` frames spread evenly over the mapping route: its recording at 1 Hz, every step-th frame."""
    spec = RecordingSpec(world, "mapping", rate_hz=1.0)
    total = len(frame_times(spec))
    step = max(1, total // count)
    return [to_frame(f.image) for i, f in enumerate(record(spec)) if i % step == 0][:count]


def builtin_room_frames(count: int) -> List[np.ndarray]:
    """The built-in room at its benchmark size (128x96), upscaled to 640x480."""
    spec = SyntheticSpec(train_frames=count, test_frames=1)
    positions, quaternions = split_poses(spec, "train")
    scene = scene_of(spec.seed)
    return [to_frame(scene.render(spec.intrinsics, p, geometry.quaternion_to_matrix(q)))
            for p, q in zip(positions, quaternions)]


def render_speed(world: str, frames: int, shadows: bool, blur: bool) -> float:
    """Frames per second of a recording after its first frame (which opens the context and uploads textures)."""
    spec = RecordingSpec(world, "mapping", shadows=shadows, motion_blur=blur)
    recording = record(spec, limit=frames + 1)
    next(recording)
    start = time.perf_counter()
    count = sum(1 for _ in recording)
    return count / (time.perf_counter() - start)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=8, help="frames per source for the statistics")
    parser.add_argument("--speed-frames", type=int, default=60, help="frames timed per world and setting")
    args = parser.parse_args()
    sources: Dict[str, Dict[str, float]] = {}
    print("photographs", flush=True)
    sources["photographs (scikit-image)"] = statistics([to_frame(photograph(n)) for n in PHOTOS])
    print("built-in room", flush=True)
    sources["built-in room (128x96, upscaled)"] = statistics(builtin_room_frames(args.frames))
    for world in WORLDS:
        print(f"world {world}", flush=True)
        sources[f"world {world}"] = statistics(sparse_world_frames(world, args.frames))
    speed: Dict[str, Dict[str, float]] = {}
    for world in WORLDS:
        print(f"render speed {world}", flush=True)
        speed[world] = {"default": render_speed(world, args.speed_frames, True, True),
                        "fast": render_speed(world, args.speed_frames, False, False)}
    save_json("realism", {"sources": sources, "speed": speed})

    lines = ["## Camera-like worlds: realism and render speed", "",
             f"`{command_line()}`; {machine()}", "",
             "Image statistics at 640x480, grey, mean over the frames of each source (world frames spread over "
             "its mapping recording, default camera). Spectrum slope: radially averaged power, Hann window, "
             "log-log fit over wavelengths of 4-64 px. Gradient: Sobel magnitude of grey in [0, 1]; "
             f"flat: share of pixels below {FLAT}.", "",
             "| source | frames | spectrum slope (range) | gradient p50 / p90 / p99 | flat | SIFT keypoints (range) |",
             "|---|---|---|---|---|---|"]
    for name, s in sources.items():
        lines.append(f"| {name} | {s['frames']} | {s['slope']:.2f} ({s['slope_min']:.2f} to {s['slope_max']:.2f}) | "
                     f"{s['grad_p50']:.3f} / {s['grad_p90']:.3f} / {s['grad_p99']:.3f} | {s['flat']:.2f} | "
                     f"{s['sift']:.0f} ({s['sift_min']:.0f}-{s['sift_max']:.0f}) |")
    lines += ["", f"Render speed at 640x480 over the first {args.speed_frames} frames of each mapping recording "
              "(after the first frame), and the time a 2000-frame recording takes:", "",
              "| world | shadows + motion blur (default) | time for 2000 frames | no shadows, no blur | time |",
              "|---|---|---|---|---|"]
    for world, s in speed.items():
        lines.append(f"| {world} | {s['default']:.1f} frames/s | {RECORDING_FRAMES / s['default'] / 60:.1f} min | "
                     f"{s['fast']:.1f} frames/s | {RECORDING_FRAMES / s['fast'] / 60:.1f} min |")
    write_section("realism", "\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
