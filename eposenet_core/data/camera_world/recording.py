"""A recording: a world's route under a condition, frame by frame through the renderer and the camera model,
with its ground-truth pose, depth and stamp. Deterministic given the seed (docs/worlds.md)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, List, Optional, Tuple

import numpy as np

from ... import geometry
from .camera import AutoExposure, CameraModel, develop
from .renderer import WorldRenderer
from .routes import Route
from .worlds import CONDITIONS, WORLDS, World, world_of

# in this order for the sensor noise's seed (a split's index), so that adding one changed no recording
SPLITS = ("mapping", "test", "validation")
START_NS = 1_700_000_000 * 1_000_000_000
BLUR_STEP_PX = 3.0     # a sub-frame for each this many pixels the image moves during the shutter
MAX_SUBFRAMES = 7      # odd counts only, so the middle sub-frame (the depth's) lies at the frame's time
NOMINAL_DEPTH_M = 1.5  # depth at which the camera's translation is converted to image motion


@dataclass(frozen=True)
class RecordingSpec:
    """Which recording: the world and its seed, ``mapping`` or ``validation`` (both under the mapping day's light)
    or ``test`` under ``condition``, the frame rate and output width (the camera's height and intrinsics
    follow)."""

    world: str
    split: str = "mapping"
    condition: str = "same"
    seed: int = 0
    rate_hz: float = 30.0
    width: int = 640
    shadows: bool = True
    motion_blur: bool = True

    def __post_init__(self):
        if self.world not in WORLDS:
            raise ValueError(f"unknown world '{self.world}' (choose from {', '.join(WORLDS)})")
        if self.split not in SPLITS:
            raise ValueError(f"split must be one of {', '.join(SPLITS)}, got '{self.split}'")
        if self.condition not in CONDITIONS:
            raise ValueError(f"unknown condition '{self.condition}' (choose from {', '.join(CONDITIONS)})")
        if not routes_of(world_of(self.world, self.seed), self.split):
            raise ValueError(f"world '{self.world}' has no {self.split} route")
        if self.split != "test" and self.condition != "same":
            raise ValueError(f"the {self.split} recording is made under the 'same' condition; conditions name test "
                             "days")
        if not 0 < self.rate_hz <= 1.0 / CameraModel.max_shutter_s:
            raise ValueError(f"the frame rate must be in (0, {1.0 / CameraModel.max_shutter_s:g}] Hz (the longest "
                             f"shutter must fit in a frame), got {self.rate_hz}")
        if self.width < 16:
            raise ValueError(f"the image width must be at least 16 pixels, got {self.width}")

    @property
    def camera(self) -> CameraModel:
        return CameraModel(rate_hz=self.rate_hz).scaled(self.width)


@dataclass
class Frame:
    """One recorded frame: stamp, RGB uint8, depth in metres (0: nothing), camera-to-world pose, the gain and
    shutter it was exposed with and the sub-frames its motion blur took."""

    stamp_ns: int
    image: np.ndarray
    depth: np.ndarray
    position: np.ndarray
    quaternion: np.ndarray
    gain: float
    shutter_s: float
    subframes: int


def routes_of(world: World, split: str) -> Tuple[Route, ...]:
    """The routes a split walks."""
    return {"mapping": world.mapping, "test": world.test, "validation": world.validation}[split]


def frame_times(spec: RecordingSpec) -> List[Tuple[int, float, float]]:
    """(route index, time on that route, time since the recording began) of every frame."""
    world = world_of(spec.world, spec.seed)
    routes = routes_of(world, spec.split)
    out, offset = [], 0.0
    for index, route in enumerate(routes):
        for t in np.arange(0.0, route.duration_s, 1.0 / spec.rate_hz):
            out.append((index, float(t), offset + float(t)))
        offset += route.duration_s
    return out


def recording_poses(spec: RecordingSpec) -> Tuple[np.ndarray, np.ndarray]:
    """Ground-truth positions [N,3] and (w, x, y, z) quaternions [N,4] of a recording, without rendering."""
    world = world_of(spec.world, spec.seed)
    routes = routes_of(world, spec.split)
    free_roll = world.stage(spec.condition).free_roll
    positions, rotations = [], []
    times = frame_times(spec)
    for index, route in enumerate(routes):
        local = [t for r, t, _ in times if r == index]
        p, r = route.poses(local, free_roll)
        positions.append(p)
        rotations.append(r)
    rotations_all = np.concatenate(rotations)
    return np.concatenate(positions), geometry.matrix_to_quaternion(rotations_all)


def _subframe_times(route, t: float, shutter_s: float, camera: CameraModel, free_roll: bool) -> np.ndarray:
    """Times inside the shutter, centred on ``t``: an odd count, enough that the image moves at most BLUR_STEP_PX
    between two (the route holds still before its start and after its end)."""
    half = shutter_s / 2
    ends = np.array([t - half, t + half])
    p, r = route.poses(ends, free_roll)
    angle = np.arccos(np.clip((np.trace(r[0].T @ r[1]) - 1) / 2, -1.0, 1.0))
    motion_px = angle * camera.fx + np.linalg.norm(p[1] - p[0]) * camera.fx / NOMINAL_DEPTH_M
    count = int(np.clip(np.ceil(motion_px / BLUR_STEP_PX), 1, MAX_SUBFRAMES))
    count += 1 - count % 2
    return np.array([t]) if count == 1 else np.linspace(ends[0], ends[1], count)


def record(spec: RecordingSpec, limit: Optional[int] = None) -> Iterator[Frame]:
    """The frames of a recording in order (the first ``limit`` only, when given)."""
    world = world_of(spec.world, spec.seed)
    stage = world.stage(spec.condition)
    routes = routes_of(world, spec.split)
    camera = spec.camera
    exposure = AutoExposure(camera)
    # the same sensor noise under every condition, so conditions differ only in what they name
    noise = np.random.default_rng([spec.seed, WORLDS.index(spec.world), SPLITS.index(spec.split)])
    times = frame_times(spec)[:limit]
    with WorldRenderer(stage, camera, shadows=spec.shadows) as renderer:
        if times:  # a recording starts settled: the exposure has seen the first view before it is recorded
            index, t, since_start = times[0]
            first_p, first_r = routes[index].poses([t], stage.free_roll)
            exposure.measure(renderer.render(first_p, first_r, np.array([since_start])).linear)
        for index, t, since_start in times:
            route = routes[index]
            settings = exposure.exposure()
            sub = _subframe_times(route, t, settings.shutter_s, camera, stage.free_roll) if spec.motion_blur \
                else np.array([t])
            positions, rotations = route.poses(sub, stage.free_roll)
            rendered = renderer.render(positions, rotations, sub + (since_start - t))
            exposure.measure(rendered.linear)
            image = develop(rendered.linear, settings, camera, noise)
            position, rotation = route.poses([t], stage.free_roll)
            yield Frame(START_NS + int(round(since_start * 1e9)), image, rendered.depth, position[0],
                        geometry.matrix_to_quaternion(rotation[0]), settings.gain, settings.shutter_s, len(sub))
