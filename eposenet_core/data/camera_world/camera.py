"""A camera model between the renderer's ideal pinhole image and a recorded frame: radial-tangential
lens distortion (ROS's plumb_bob), auto-exposure that lags the scene brightness, Poisson-Gaussian sensor
noise, a tone curve and 8-bit quantisation (docs/worlds.md, "Camera model").

Pixel centres lie at integer + 0.5 as in the rest of the project (data/synthetic_scene.Intrinsics), so
scaling an image by s scales every continuous pixel coordinate by s.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Dict, Optional, Tuple

import cv2
import numpy as np

# pyrender writes display values: linear radiance raised to 1/2.2 (its mesh.frag); we undo that.
RENDER_GAMMA = 2.2


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics at the output size, plumb_bob distortion (k1, k2, p1, p2, k3) and the sensor's traits.

    The default is a 7-Scenes-like RGB camera (fx = fy = 585 at 640x480) with mild barrel distortion,
    recording at 30 Hz with a 1/100 s shutter.
    """

    width: int = 640
    height: int = 480
    fx: float = 585.0
    fy: float = 585.0
    cx: float = 320.0
    cy: float = 240.0
    distortion: Tuple[float, float, float, float, float] = (-0.10, 0.03, 0.0, 0.0, 0.0)
    rate_hz: float = 30.0
    reference_shutter_s: float = 0.004  # the exposure time at which the renderer's radiance is recorded as is
    min_shutter_s: float = 0.001
    max_shutter_s: float = 0.016
    full_well: float = 4000.0     # electrons at base gain: photon noise ~ sqrt(signal * full_well)
    read_noise: float = 6.0       # electrons (Gaussian)
    max_gain: float = 16.0
    target_level: float = 0.18    # linear mean the auto-exposure drives the frame to (18% grey)
    exposure_lag_s: float = 0.5   # time constant of the auto-exposure's response

    def scaled(self, width: int) -> "CameraModel":
        """The same camera at another output width (height and intrinsics scaled alike)."""
        s = width / self.width
        return replace(self, width=int(width), height=int(round(self.height * s)), fx=self.fx * s, fy=self.fy * s,
                       cx=self.cx * s, cy=self.cy * s)

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, points_world: np.ndarray, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """Pixel coordinates [N,2] (continuous, centres at +0.5) of world points seen from a camera-to-world
        pose, distortion applied; points behind the camera come back as NaN."""
        points_cam = (np.asarray(points_world, float) - np.asarray(position, float)) @ np.asarray(rotation, float)
        uv, _ = cv2.projectPoints(points_cam.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.matrix(),
                                  np.asarray(self.distortion, float))
        uv = uv.reshape(-1, 2)
        uv[points_cam[:, 2] <= 0] = np.nan
        return uv

    def camera_info(self) -> Dict:
        """The sensor_msgs/CameraInfo fields (without header) of this camera, principal point in ROS's
        convention (pixel centres at integers, so half a pixel less than ours)."""
        return camera_info_fields(self.width, self.height, self.fx, self.fy, self.cx, self.cy, self.distortion)


def camera_info_fields(width: int, height: int, fx: float, fy: float, cx: float, cy: float,
                       distortion=(0.0,) * 5) -> Dict:
    """sensor_msgs/CameraInfo fields from intrinsics whose pixel centres lie at integer + 0.5 (the project's
    convention); ROS and OpenCV put them at integers, so cx and cy are written half a pixel less."""
    cx, cy = cx - 0.5, cy - 0.5
    return {"height": height, "width": width, "distortion_model": "plumb_bob", "d": [float(v) for v in distortion],
            "k": [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0], "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            "p": [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0], "binning_x": 0, "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}}


@dataclass(frozen=True)
class PinholeView:
    """The ideal pinhole image the renderer draws so that, distorted, it covers the whole output frame."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float


def _ideal_coordinates(camera: CameraModel, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Normalised undistorted coordinates (x/z, y/z) of distorted output pixel coordinates."""
    points = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2).astype(np.float64)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
    ideal = cv2.undistortPointsIter(points, camera.matrix(), np.asarray(camera.distortion, float), None, None,
                                    criteria)
    return ideal.reshape(-1, 2)


class LensWarp:
    """Where each output pixel samples the pinhole render: built once per camera, applied with cv2.remap."""

    def __init__(self, camera: CameraModel):
        self.camera = camera
        u, v = np.meshgrid(np.arange(camera.width) + 0.5, np.arange(camera.height) + 0.5)
        ideal = _ideal_coordinates(camera, u, v)
        # the pinhole view keeps the output's focal length and grows to hold every ray (pyrender's 4x
        # multisampling and mipmapped textures anti-alias it)
        fx, fy = camera.fx, camera.fy
        x_lo, y_lo = ideal.min(axis=0)
        x_hi, y_hi = ideal.max(axis=0)
        half_w = max(-x_lo, x_hi) * fx + 2
        half_h = max(-y_lo, y_hi) * fy + 2
        width, height = int(np.ceil(2 * half_w)), int(np.ceil(2 * half_h))
        self.view = PinholeView(width, height, fx, fy, width / 2.0, height / 2.0)
        # cv2.remap samples at integer indices, i.e. at pixel centres (index + 0.5 continuous)
        self.map_x = (ideal[:, 0] * fx + self.view.cx - 0.5).reshape(camera.height, camera.width).astype(np.float32)
        self.map_y = (ideal[:, 1] * fy + self.view.cy - 0.5).reshape(camera.height, camera.width).astype(np.float32)

    def colour(self, pinhole: np.ndarray) -> np.ndarray:
        """Distorted output image from a pinhole render (float32 [H,W,3]), sampled bilinearly."""
        return cv2.remap(pinhole, self.map_x, self.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def depth(self, pinhole_depth: np.ndarray) -> np.ndarray:
        """Distorted depth (z along the optical axis, metres; 0 where nothing) by nearest sampling, so no depth
        is invented across an edge."""
        return cv2.remap(pinhole_depth, self.map_x, self.map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)


@dataclass(frozen=True)
class Exposure:
    """How one frame is exposed: its shutter time (which sets the motion blur) and its analogue gain."""

    shutter_s: float
    gain: float

    def factor(self, camera: CameraModel) -> float:
        """The multiplier from rendered radiance to recorded signal."""
        return self.shutter_s / camera.reference_shutter_s * self.gain


class AutoExposure:
    """Drives the frame's mean linear level to the camera's target, shutter first (up to its longest), then
    gain, with a first-order lag: after a light goes out a few frames are dark before it catches up, as a real
    camera's are. A frame is exposed with what the frames before it measured."""

    def __init__(self, camera: CameraModel):
        self.camera = camera
        self.wanted: Optional[float] = None  # exposure factor, None until the first frame was measured

    def exposure(self) -> Exposure:
        """The shutter and gain for the next frame (the reference shutter before anything was measured)."""
        c = self.camera
        factor = 1.0 if self.wanted is None else self.wanted
        shutter = float(np.clip(factor * c.reference_shutter_s, c.min_shutter_s, c.max_shutter_s))
        gain = float(np.clip(factor * c.reference_shutter_s / shutter, 1.0, c.max_gain))
        return Exposure(shutter, gain)

    def measure(self, linear: np.ndarray) -> None:
        """Take a frame's radiance (before exposure) and move the exposure towards what it asks for."""
        c = self.camera
        wanted = c.target_level / (float(np.mean(linear)) + 1e-6)
        lowest, highest = c.min_shutter_s / c.reference_shutter_s, c.max_shutter_s / c.reference_shutter_s * c.max_gain
        wanted = float(np.clip(wanted, lowest, highest))
        if self.wanted is None:  # a recording starts settled
            self.wanted = wanted
            return
        alpha = 1.0 - np.exp(-1.0 / (c.rate_hz * c.exposure_lag_s))
        self.wanted = float(np.exp((1 - alpha) * np.log(self.wanted) + alpha * np.log(wanted)))


# pyrender clips at display white; a pixel near white in every channel is lifted towards this level, so a
# short exposure keeps it white (lifting one channel alone would shift the hue; the ramp avoids a hard edge)
SATURATED = 4.0
LIFT_FROM = 230


# per-frame work as table look-ups: a power over every pixel cost 40 ms of a 640x480 frame
_LINEAR_TABLE = ((np.arange(256) / 255.0) ** RENDER_GAMMA).astype(np.float32)
_LIFT_TABLE = (np.clip((np.arange(256) - LIFT_FROM) / (255 - LIFT_FROM), 0, 1) ** 2).astype(np.float32)


def to_linear(display: np.ndarray) -> np.ndarray:
    """pyrender's display-referred uint8 colour [H,W,3] as linear float32 radiance (white lifted to SATURATED)."""
    linear = _LINEAR_TABLE[display]
    lift = _LIFT_TABLE[display.min(axis=-1)][..., None]
    return linear + lift * (SATURATED - linear)


WHITE = 2.0          # the linear level the tone curve maps to full scale
TONE_STEPS = 16384   # the tone curve is tabulated over [0, WHITE) in this many steps (a fraction of a code each)


def tone_curve(linear: np.ndarray) -> np.ndarray:
    """Extended Reinhard (white point WHITE), then the sRGB transfer curve: highlights roll off towards WHITE
    and clip past it, shadows keep every 8-bit code."""
    x = np.maximum(linear, 0.0)
    compressed = np.minimum(x * (1.0 + x / WHITE ** 2) / (1.0 + x), 1.0)
    return np.where(compressed <= 0.0031308, 12.92 * compressed, 1.055 * np.power(compressed, 1 / 2.4) - 0.055)


_TONE_TABLE = np.clip(np.round(tone_curve((np.arange(TONE_STEPS) + 0.5) * WHITE / TONE_STEPS) * 255), 0,
                      255).astype(np.uint8)


def develop(linear: np.ndarray, exposure: Exposure, camera: CameraModel, rng: np.random.Generator) -> np.ndarray:
    """A recorded RGB uint8 frame: exposure, Poisson-Gaussian noise, tone curve, 8-bit quantisation.

    Noise follows the Poisson-Gaussian model in its heteroscedastic-Gaussian form (variance a * x + b, with
    a = gain / full_well and b = (gain * read_noise / full_well)^2), so a higher gain is noisier.
    """
    gain = exposure.gain
    exposed = linear * np.float32(exposure.factor(camera))
    a = gain / camera.full_well
    b = (gain * camera.read_noise / camera.full_well) ** 2
    sigma = np.sqrt(a * np.maximum(exposed, 0.0) + b).astype(np.float32)
    noisy = exposed + sigma * rng.standard_normal(exposed.shape, dtype=np.float32)
    index = np.clip(noisy * np.float32(TONE_STEPS / WHITE), 0, TONE_STEPS - 1).astype(np.int32)
    return _TONE_TABLE[index]


def jpeg(image_rgb: np.ndarray, quality: int = 85) -> bytes:
    """JPEG bytes of an RGB frame, as a camera driver's image/compressed topic carries them."""
    ok, data = cv2.imencode(".jpg", cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return data.tobytes()
