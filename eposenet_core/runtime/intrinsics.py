"""Pinhole intrinsics with plumb_bob distortion, in OpenCV's and ROS's pixel convention (pixel centres at
integers), as sensor_msgs/CameraInfo and camera_calibration's YAML give them; what the localization map and
the geometric pose work in (docs/geometric.md). numpy only.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Mapping, Sequence, Tuple

import numpy as np

DISTORTION_TERMS = 5  # k1, k2, p1, p2, k3


@dataclass(frozen=True)
class CameraIntrinsics:
    """An image size, focal lengths and principal point [px, centres at integers] and (k1, k2, p1, p2, k3)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: Tuple[float, ...] = (0.0,) * DISTORTION_TERMS

    def __post_init__(self) -> None:
        values = (self.width, self.height, self.fx, self.fy, self.cx, self.cy, *self.distortion)
        if not all(np.isfinite(values)) or min(self.width, self.height, self.fx, self.fy) <= 0:
            raise ValueError(f"intrinsics need a positive size and focal length and finite values, not {self}")
        if len(self.distortion) != DISTORTION_TERMS:
            raise ValueError(f"distortion has {len(self.distortion)} terms; plumb_bob has {DISTORTION_TERMS}")

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def coefficients(self) -> np.ndarray:
        return np.asarray(self.distortion, np.float64)

    def for_size(self, width: int, height: int) -> "CameraIntrinsics":
        """The same camera recording ``width`` x ``height`` frames (a resized image: pixel corners scale, so
        a centre at integer c moves to (c + 0.5) s - 0.5)."""
        if (width, height) == (self.width, self.height):
            return self
        if abs(width * self.height - height * self.width) > 0.01 * width * self.height:
            raise ValueError(f"a {width}x{height} frame is not the {self.width}x{self.height} camera resized (another "
                             "aspect ratio: cropped, or another camera); give its own intrinsics (camera_info)")
        sx, sy = width / self.width, height / self.height
        return replace(self, width=int(width), height=int(height), fx=self.fx * sx, fy=self.fy * sy,
                       cx=(self.cx + 0.5) * sx - 0.5, cy=(self.cy + 0.5) * sy - 0.5)

    def to_list(self) -> list:
        return [self.width, self.height, self.fx, self.fy, self.cx, self.cy, *self.distortion]

    @classmethod
    def from_list(cls, values: Sequence[float]) -> "CameraIntrinsics":
        values = [float(v) for v in values]
        if len(values) != 6 + DISTORTION_TERMS:
            raise ValueError(f"intrinsics are {6 + DISTORTION_TERMS} numbers (size, focal lengths, principal "
                             f"point, distortion), not {len(values)}")
        return cls(int(values[0]), int(values[1]), *values[2:6], tuple(values[6:]))

    @classmethod
    def from_camera_info(cls, info: Mapping[str, Any]) -> "CameraIntrinsics":
        """From sensor_msgs/CameraInfo fields (width, height, k, d; a message's attributes as a mapping)."""
        k, d = [float(v) for v in info["k"]], [float(v) for v in info["d"]]
        if len(k) != 9:
            raise ValueError(f"CameraInfo k has {len(k)} entries, not 9")
        d = (d + [0.0] * DISTORTION_TERMS)[:DISTORTION_TERMS]
        return cls(int(info["width"]), int(info["height"]), k[0], k[4], k[2], k[5], tuple(d))
