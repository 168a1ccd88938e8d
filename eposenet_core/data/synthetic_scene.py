"""The built-in synthetic scene: a textured room with objects, ray-cast from 6-DoF camera poses.

World frame: x and y horizontal, z up, metres; the room spans
[-4, 4] x [-3, 3] x [0, 3]. Every face of the room and of the boxes inside it
carries its own procedural, seed-determined texture (discs, bars, gradients),
so a view determines the pose. Cameras use OpenCV axes (x right, y down,
z forward) and a pinhole model with known intrinsics.

Training and test frames come from different trajectories through the same
room: loops at different radii, heights and gaze patterns, as in 7-Scenes
where test sequences are separate recordings of the same space.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import List, Tuple

import cv2
import numpy as np

from .. import geometry

ROOM_MIN = np.array([-4.0, -3.0, 0.0])
ROOM_MAX = np.array([4.0, 3.0, 3.0])
TEXTURE_SIZE = 256


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels (OpenCV convention, pixel centres at integer + 0.5)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float) -> "Intrinsics":
        f = 0.5 * width / np.tan(np.radians(hfov_deg) / 2)
        return cls(width, height, f, f, width / 2.0, height / 2.0)

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])


def camera_rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """Camera-to-world rotation of a camera looking along heading ``yaw`` (about +z), tilted up by
    ``pitch`` and rolled by ``roll`` about its optical axis (radians)."""
    forward = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)])
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    base = np.stack([right, down, forward], axis=1)
    c, s = np.cos(roll), np.sin(roll)
    roll_about_z = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    return base @ roll_about_z


def camera_roll(rotation: np.ndarray) -> float:
    """Roll (radians) of a camera-to-world rotation built by :func:`camera_rotation`: the angle of
    the image x axis out of the horizontal plane, measured about the optical axis."""
    x_axis, y_axis = rotation[:, 0], rotation[:, 1]
    return float(np.arctan2(-x_axis[2], -y_axis[2]))


def _texture(rng: np.random.Generator) -> np.ndarray:
    """A procedural RGB texture: a colour gradient, bars and many coloured discs."""
    size = TEXTURE_SIZE
    yy, xx = np.mgrid[0:size, 0:size] / size
    c0, c1 = rng.uniform(40, 215, size=(2, 3))
    angle = rng.uniform(0, np.pi)
    ramp = np.cos(angle) * xx + np.sin(angle) * yy
    tex = (c0[None, None] * (1 - ramp[..., None]) + c1[None, None] * ramp[..., None])
    freq, phase, orient = rng.uniform(3, 9), rng.uniform(0, 2 * np.pi), rng.uniform(0, np.pi)
    bars = np.sin(2 * np.pi * freq * (np.cos(orient) * xx + np.sin(orient) * yy) + phase)
    tex = tex + 35 * bars[..., None] * rng.uniform(-1, 1, size=3)[None, None]
    tex = np.clip(tex, 0, 255).astype(np.uint8)
    for _ in range(int(rng.integers(25, 45))):
        centre = tuple(int(v) for v in rng.integers(0, size, size=2))
        radius = int(rng.integers(4, 28))
        colour = tuple(int(v) for v in rng.integers(0, 256, size=3))
        if rng.random() < 0.5:
            cv2.circle(tex, centre, radius, colour, thickness=-1)
        else:
            corner = (centre[0] + int(rng.integers(-30, 30)), centre[1] + int(rng.integers(-30, 30)))
            cv2.rectangle(tex, centre, corner, colour, thickness=-1)
    return cv2.GaussianBlur(tex, (3, 3), 0)


class SyntheticScene:
    """The seed-determined room, its textures and a renderer."""

    def __init__(self, seed: int = 0):
        rng = np.random.default_rng(seed)
        self.seed = seed
        boxes: List[Tuple[np.ndarray, np.ndarray]] = [(ROOM_MIN, ROOM_MAX)]
        # A central pillar and furniture along the walls, clear of the camera loops.
        boxes.append((np.array([-0.35, -0.35, 0.0]), np.array([0.35, 0.35, 3.0])))
        for x_side, y_side in ((-1, -1), (-1, 1), (1, -1), (1, 1), (0, -1), (0, 1)):
            size = rng.uniform([0.5, 0.4, 0.6], [1.0, 0.7, 1.8])
            centre = np.array([x_side * rng.uniform(2.6, 3.2) if x_side else rng.uniform(-0.8, 0.8),
                               y_side * rng.uniform(2.3, 2.6), 0.0])
            lo = centre - np.array([size[0] / 2, size[1] / 2, 0.0])
            boxes.append((lo, lo + size))
        self.boxes = boxes
        self.textures = np.stack([_texture(rng) for _ in range(6 * len(boxes))])
        # Per-face brightness gives shading cues beyond the textures themselves.
        self.shade = rng.uniform(0.75, 1.0, size=6 * len(boxes))
        for array in (self.textures, self.shade):
            array.setflags(write=False)  # scene_of() shares one scene between datasets

    def render(self, intrinsics: Intrinsics, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """RGB uint8 image (height, width, 3) seen from a camera-to-world pose."""
        u, v = np.meshgrid(np.arange(intrinsics.width) + 0.5, np.arange(intrinsics.height) + 0.5)
        rays = np.stack([(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy,
                         np.ones_like(u)], axis=-1).reshape(-1, 3)
        d = rays @ np.asarray(rotation).T
        o = np.asarray(position, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
        n = d.shape[0]
        best_t = np.full(n, np.inf)
        best_face = np.zeros(n, dtype=np.int64)
        for index, (lo, hi) in enumerate(self.boxes):
            t1 = (lo - o) * inv
            t2 = (hi - o) * inv
            t_near, t_far = np.minimum(t1, t2), np.maximum(t1, t2)
            if index == 0:  # inside the room: the ray leaves through the nearest far face
                t_hit = t_far.min(axis=1)
                axis = t_far.argmin(axis=1)
                side = (d[np.arange(n), axis] > 0).astype(np.int64)
                hit = np.ones(n, dtype=bool)
            else:
                t_enter, t_exit = t_near.max(axis=1), t_far.min(axis=1)
                hit = (t_enter <= t_exit) & (t_enter > 1e-6)
                t_hit = t_enter
                axis = t_near.argmax(axis=1)
                side = (d[np.arange(n), axis] < 0).astype(np.int64)
            closer = hit & (t_hit < best_t)
            best_t = np.where(closer, t_hit, best_t)
            best_face = np.where(closer, 6 * index + 2 * axis + side, best_face)
        points = o + best_t[:, None] * d
        box = best_face // 6
        axis = (best_face % 6) // 2
        lo = np.stack([b[0] for b in self.boxes])[box]
        hi = np.stack([b[1] for b in self.boxes])[box]
        rel = (points - lo) / np.maximum(hi - lo, 1e-9)
        # Texture coordinates: the two coordinates of the face plane.
        first = np.where(axis == 0, 1, 0)
        second = np.where(axis == 2, 1, 2)
        idx = np.arange(n)
        s = np.clip((rel[idx, first] * TEXTURE_SIZE).astype(np.int64), 0, TEXTURE_SIZE - 1)
        t = np.clip((rel[idx, second] * TEXTURE_SIZE).astype(np.int64), 0, TEXTURE_SIZE - 1)
        colour = self.textures[best_face, t, s].astype(np.float64)
        fog = 1.0 / (1.0 + 0.04 * best_t)
        colour *= (self.shade[best_face] * (0.6 + 0.4 * fog))[:, None]
        return np.clip(colour, 0, 255).astype(np.uint8).reshape(intrinsics.height, intrinsics.width, 3)


@lru_cache(maxsize=8)
def scene_of(seed: int) -> SyntheticScene:
    """The room of ``seed``, built once per process: its textures take about a second, and a run or an
    evaluation opens several splits of the same room."""
    return SyntheticScene(seed)


@dataclass(frozen=True)
class TrajectorySpec:
    """A loop through the room: ellipse scale, height, gaze oscillation and its phase."""

    scale: float
    height: float
    gaze_amplitude_deg: float
    phase: float


# Eight training loops spread over radius, height and gaze phase, so every part of the room is
# seen from many directions; the two test loops lie between them with gaze patterns of their own.
TRAIN_LOOPS = tuple(
    TrajectorySpec(scale, height, amplitude, phase)
    for scale, height, amplitude, phase in zip(
        (0.80, 1.20, 0.90, 1.10, 0.85, 1.15, 0.95, 1.05),
        (1.20, 1.85, 1.50, 1.30, 1.75, 1.55, 1.95, 1.25),
        (50.0, 60.0, 45.0, 70.0, 55.0, 40.0, 65.0, 50.0),
        (0.0, 0.8, 1.6, 2.4, 3.2, 4.0, 4.8, 5.6),
    )
)
TEST_LOOPS = (
    TrajectorySpec(0.92, 1.45, 55.0, 0.4),
    TrajectorySpec(1.08, 1.70, 50.0, 3.6),
)
ELLIPSE_RADII = (2.0, 1.3)


def trajectory(loops: Tuple[TrajectorySpec, ...], n_frames: int, roll_deg: float,
               rng: np.random.Generator) -> List[Tuple[np.ndarray, np.ndarray]]:
    """``n_frames`` camera-to-world poses (position, rotation matrix) spread over ``loops``.

    The camera circles the central pillar, its gaze sweeping between the pillar
    and the walls; roll is drawn uniformly in [-roll_deg, roll_deg].
    """
    poses = []
    per_loop = np.array_split(np.arange(n_frames), len(loops))
    for spec, frames in zip(loops, per_loop):
        for k, _ in enumerate(frames):
            theta = 2 * np.pi * k / max(len(frames), 1) + spec.phase
            a, b = ELLIPSE_RADII[0] * spec.scale, ELLIPSE_RADII[1] * spec.scale
            pos = np.array([a * np.cos(theta), b * np.sin(theta),
                            spec.height + 0.15 * np.sin(3 * theta + spec.phase)])
            pos[:2] += rng.normal(scale=0.03, size=2)
            heading = np.arctan2(b * np.cos(theta), -a * np.sin(theta))  # direction of travel
            yaw = heading + np.radians(spec.gaze_amplitude_deg) * np.sin(2 * theta + spec.phase) \
                + rng.normal(scale=0.05)
            pitch = np.radians(12.0) * np.sin(5 * theta + spec.phase) + rng.normal(scale=0.02)
            roll = np.radians(rng.uniform(-roll_deg, roll_deg)) if roll_deg > 0 else 0.0
            poses.append((pos, camera_rotation(yaw, pitch, roll)))
    return poses


@dataclass(frozen=True)
class SyntheticSpec:
    """What to render: the scene seed, image size, frame counts and roll ranges."""

    seed: int = 0
    width: int = 128
    height: int = 96
    hfov_deg: float = 70.0
    train_frames: int = 1600
    test_frames: int = 200
    train_roll_deg: float = 10.0
    test_roll_deg: float = 10.0

    @property
    def intrinsics(self) -> Intrinsics:
        return Intrinsics.from_fov(self.width, self.height, self.hfov_deg)


def split_loop_ids(spec: SyntheticSpec, split: str) -> np.ndarray:
    """Index of the loop (the recording) each frame of a split comes from, as :func:`trajectory` deals them."""
    loops = TRAIN_LOOPS if split == "train" else TEST_LOOPS
    n = spec.train_frames if split == "train" else spec.test_frames
    return np.concatenate([np.full(len(part), k, dtype=np.int64)
                           for k, part in enumerate(np.array_split(np.arange(n), len(loops)))])


def split_poses(spec: SyntheticSpec, split: str) -> Tuple[np.ndarray, np.ndarray]:
    """Positions [N,3] and (w,x,y,z) quaternions [N,4] of a split ('train' or 'test')."""
    if split not in ("train", "test"):
        raise ValueError(f"synthetic split must be 'train' or 'test', got '{split}'")
    rng = np.random.default_rng([spec.seed, 0 if split == "train" else 1])
    loops = TRAIN_LOOPS if split == "train" else TEST_LOOPS
    n = spec.train_frames if split == "train" else spec.test_frames
    roll = spec.train_roll_deg if split == "train" else spec.test_roll_deg
    poses = trajectory(loops, n, roll, rng)
    positions = np.stack([p for p, _ in poses]) if poses else np.zeros((0, 3))
    quats = geometry.matrix_to_quaternion(np.stack([r for _, r in poses])) if poses else np.zeros((0, 4))
    return positions, quats
