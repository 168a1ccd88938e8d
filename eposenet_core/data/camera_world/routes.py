"""Camera routes: a smooth walk through waypoints at walking speed, the gaze sweeping about the direction of
travel, as a continuous function of time (so motion blur can sample inside a frame's shutter)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence, Tuple

import numpy as np

from ..synthetic_scene import camera_rotation

SAMPLES_PER_SEGMENT = 64


def _catmull_rom(points: np.ndarray, closed: bool) -> np.ndarray:
    """A dense polyline through ``points`` [K,2] by centripetal-free (uniform) Catmull-Rom interpolation."""
    p = np.concatenate([points[-1:], points, points[:2]]) if closed else \
        np.concatenate([points[:1], points, points[-1:]])
    segments = len(points) if closed else len(points) - 1
    s = np.linspace(0, 1, SAMPLES_PER_SEGMENT, endpoint=False)[:, None]
    out = []
    for i in range(segments):
        p0, p1, p2, p3 = p[i], p[i + 1], p[i + 2], p[i + 3]
        out.append(0.5 * (2 * p1 + (-p0 + p2) * s + (2 * p0 - 5 * p1 + 4 * p2 - p3) * s ** 2
                          + (-p0 + 3 * p1 - 3 * p2 + p3) * s ** 3))
    out.append(p[segments + 1][None] if not closed else p[1][None])
    return np.concatenate(out)


@dataclass(frozen=True)
class Route:
    """A walk through ``waypoints`` (x, y) at ``height`` +/- a bob, ``speed`` m/s; the gaze swings by
    ``gaze_deg`` about the heading with period ``gaze_period_s``, pitch by ``pitch_deg``, roll by ``roll_deg``
    (a hand's wobble), or turns through all of +/-180 deg when the stage rolls freely."""

    waypoints: Tuple[Tuple[float, float], ...]
    height: float = 1.4
    speed: float = 0.35
    gaze_deg: float = 50.0
    gaze_period_s: float = 9.0
    pitch_deg: float = 12.0
    roll_deg: float = 4.0
    closed: bool = True
    phase: float = 0.0

    def _polyline(self) -> Tuple[np.ndarray, np.ndarray]:
        line = _catmull_rom(np.asarray(self.waypoints, float), self.closed)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
        return line, arc

    @property
    def duration_s(self) -> float:
        return float(self._polyline()[1][-1] / self.speed)

    def poses(self, times: Sequence[float], free_roll: bool = False) -> Tuple[np.ndarray, np.ndarray]:
        """Positions [N,3] and camera-to-world rotations [N,3,3] (OpenCV axes) at ``times`` (seconds)."""
        line, arc = self._polyline()
        t = np.asarray(times, float)
        s = np.clip(t * self.speed, 0.0, arc[-1])
        x, y = np.interp(s, arc, line[:, 0]), np.interp(s, arc, line[:, 1])
        ahead, behind = np.clip(s + 0.05, 0, arc[-1]), np.clip(s - 0.05, 0, arc[-1])
        heading = np.arctan2(np.interp(ahead, arc, line[:, 1]) - np.interp(behind, arc, line[:, 1]),
                             np.interp(ahead, arc, line[:, 0]) - np.interp(behind, arc, line[:, 0]))
        w = 2 * np.pi / self.gaze_period_s
        yaw = heading + np.radians(self.gaze_deg) * np.sin(w * t + self.phase)
        pitch = np.radians(self.pitch_deg) * np.sin(0.61 * w * t + 1.3 + self.phase)
        z = self.height + 0.12 * np.sin(0.37 * w * t + self.phase) + 0.015 * np.sin(2 * np.pi * 1.8 * t)
        if free_roll:  # a hand or a drone: the roll turns through every angle, not only a wobble
            roll = np.pi * np.sin(2 * np.pi * t / 17.0 + self.phase) + 0.6 * np.sin(2 * np.pi * t / 5.3)
            roll = (roll + np.pi) % (2 * np.pi) - np.pi
        else:
            roll = np.radians(self.roll_deg) * np.sin(2 * np.pi * t / 3.7 + self.phase)
        rotations = np.stack([camera_rotation(a, b, c) for a, b, c in zip(yaw, pitch, roll)]) if len(t) else \
            np.zeros((0, 3, 3))
        return np.stack([x, y, z], axis=1), rotations
