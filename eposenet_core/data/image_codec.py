"""Decode sensor_msgs/Image and CompressedImage payloads to RGB arrays, without cv_bridge or rclpy.

The ROS node and the bag loader both call these functions with the message
fields, so a frame decodes the same way live and from a recording. Every
failure raises :class:`ImageDecodeError` whose ``reason`` is a short,
stable key (it names the diagnostics counter).
"""
from __future__ import annotations

from typing import Optional

import cv2
import numpy as np

# encoding -> (bytes per pixel, channel order conversion to RGB)
_PACKED = {
    "rgb8": (3, None),
    "bgr8": (3, cv2.COLOR_BGR2RGB),
    "rgba8": (4, cv2.COLOR_RGBA2RGB),
    "bgra8": (4, cv2.COLOR_BGRA2RGB),
    "mono8": (1, cv2.COLOR_GRAY2RGB),
    "8uc1": (1, cv2.COLOR_GRAY2RGB),
    "8uc3": (3, cv2.COLOR_BGR2RGB),
}
_YUV422 = {"yuv422": cv2.COLOR_YUV2RGB_UYVY, "uyvy": cv2.COLOR_YUV2RGB_UYVY,
           "yuv422_yuy2": cv2.COLOR_YUV2RGB_YUY2, "yuyv": cv2.COLOR_YUV2RGB_YUY2}
_MONO16 = ("mono16", "16uc1")

SUPPORTED_ENCODINGS = tuple(_PACKED) + tuple(_YUV422) + _MONO16


class ImageDecodeError(ValueError):
    """A frame that cannot be turned into an image; ``reason`` is a short machine-readable key."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


def _as_bytes(data) -> np.ndarray:
    """A uint8 view of message data given as bytes, bytearray, memoryview, array.array or list."""
    if isinstance(data, (bytes, bytearray, memoryview)):
        return np.frombuffer(data, dtype=np.uint8)
    try:
        return np.frombuffer(memoryview(data).cast("B"), dtype=np.uint8)
    except TypeError:
        return np.asarray(data, dtype=np.uint8)


def _check_size(width: int, height: int, max_pixels: Optional[int]) -> None:
    if width <= 0 or height <= 0:
        raise ImageDecodeError("zero_size", f"image has zero size ({width}x{height})")
    if max_pixels is not None and width * height > max_pixels:
        raise ImageDecodeError(
            "too_large", f"image of {width}x{height} = {width * height} pixels exceeds max_image_pixels={max_pixels}")


def bytes_per_pixel(encoding: str) -> int:
    """Bytes per pixel of a supported raw encoding."""
    key = encoding.lower()
    if key in _PACKED:
        return _PACKED[key][0]
    if key in _YUV422 or key in _MONO16:
        return 2
    raise ImageDecodeError("unknown_encoding",
                           f"unsupported encoding '{encoding}' (supported: {', '.join(SUPPORTED_ENCODINGS)})")


def decode_image(encoding: str, width: int, height: int, step: int, is_bigendian: bool, data,
                 max_pixels: Optional[int] = None) -> np.ndarray:
    """RGB uint8 array (height, width, 3) of a raw sensor_msgs/Image.

    Rows may be padded (``step`` larger than width * bytes per pixel); mono
    images are replicated to three channels and mono16 is scaled to 8 bits.
    """
    bpp = bytes_per_pixel(encoding)
    _check_size(width, height, max_pixels)
    row = width * bpp
    if step < row:
        raise ImageDecodeError("bad_step", f"step {step} is smaller than one row of {width} x {bpp} bytes")
    buf = _as_bytes(data)
    if buf.size < step * height:
        raise ImageDecodeError("short_data", f"data has {buf.size} bytes, step*height needs {step * height}")
    rows = buf[: step * height].reshape(height, step)[:, :row]
    key = encoding.lower()
    if key in _MONO16:
        dtype = ">u2" if is_bigendian else "<u2"
        mono16 = np.ascontiguousarray(rows).view(dtype).reshape(height, width)
        mono8 = (mono16.astype(np.uint32) * 255 + 32767) // 65535
        return cv2.cvtColor(mono8.astype(np.uint8), cv2.COLOR_GRAY2RGB)
    if key in _YUV422:
        if width % 2:
            raise ImageDecodeError("bad_size", f"{encoding} needs an even width, got {width}")
        packed = np.ascontiguousarray(rows).reshape(height, width, 2)
        return cv2.cvtColor(packed, _YUV422[key])
    pixels = np.ascontiguousarray(rows).reshape(height, width, bpp)
    conversion = _PACKED[key][1]
    if conversion is None:
        return pixels.copy()
    if bpp == 1:
        pixels = pixels[:, :, 0]
    return cv2.cvtColor(pixels, conversion)


def decode_compressed(format_name: str, data, max_pixels: Optional[int] = None) -> np.ndarray:
    """RGB uint8 array of a sensor_msgs/CompressedImage (jpeg or png; mono is replicated)."""
    buf = _as_bytes(data)
    if buf.size == 0:
        raise ImageDecodeError("bad_compressed", f"empty compressed image (format '{format_name}')")
    header_ok = buf[:3].tobytes() == b"\xff\xd8\xff" or buf[:8].tobytes() == b"\x89PNG\r\n\x1a\n"
    if not header_ok:
        raise ImageDecodeError("bad_compressed", f"compressed data (format '{format_name}') is neither JPEG nor PNG")
    if max_pixels is not None:
        # Read the size before decoding, so an oversized frame costs no decode.
        ok, size = _compressed_size(buf)
        if ok:
            _check_size(size[0], size[1], max_pixels)
    image = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    if image is None:
        raise ImageDecodeError("bad_compressed", f"could not decode compressed image (format '{format_name}')")
    _check_size(image.shape[1], image.shape[0], max_pixels)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


DEPTH_ENCODINGS = ("16uc1", "mono16", "32fc1")  # millimetres (0: none), metres (0, NaN or inf: none)


def decode_depth(message) -> np.ndarray:
    """Depth [m] along the optical axis (float32 [H, W], NaN where the sensor saw nothing) of a depth Image
    message: 16UC1 in millimetres, as RealSense and Kinect drivers publish it, or 32FC1 in metres (REP 118)."""
    key = message.encoding.lower()
    if key not in DEPTH_ENCODINGS:
        raise ImageDecodeError("unknown_encoding", f"depth encoding '{message.encoding}' is not one of 16UC1 "
                               "(millimetres) or 32FC1 (metres)")
    width, height, step = message.width, message.height, message.step
    _check_size(width, height, None)
    bpp = 2 if key != "32fc1" else 4
    buf = _as_bytes(message.data)
    if step < width * bpp or buf.size < step * height:
        raise ImageDecodeError("short_data", f"depth data of {buf.size} bytes, step {step}, does not hold "
                               f"{width}x{height} pixels of {bpp} bytes")
    rows = np.ascontiguousarray(buf[: step * height].reshape(height, step)[:, :width * bpp])
    order = ">" if message.is_bigendian else "<"
    if key == "32fc1":
        metres = rows.view(order + "f4").reshape(height, width).astype(np.float32)
        metres[~(np.isfinite(metres) & (metres > 0))] = np.nan
        return metres
    raw = rows.view(order + "u2").reshape(height, width)
    metres = raw.astype(np.float32) / 1000.0
    metres[(raw == 0) | (raw == np.iinfo(np.uint16).max)] = np.nan
    return metres


def decode_message(message, compressed: bool, max_pixels: Optional[int] = None) -> np.ndarray:
    """RGB array of an Image or CompressedImage message: an rclpy message or a decoded bag record."""
    if compressed:
        return decode_compressed(message.format, message.data, max_pixels)
    return decode_image(message.encoding, message.width, message.height, message.step,
                        bool(message.is_bigendian), message.data, max_pixels)


# JPEG start-of-frame markers (baseline, progressive, lossless, ...): every SOFn but DHT, JPG and DAC.
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def _jpeg_size(buf: np.ndarray):
    """(ok, (width, height)) from the first start-of-frame segment of a JPEG, without decoding it."""
    data = buf.tobytes()
    i = 2
    while i + 9 <= len(data):
        if data[i] != 0xFF:
            return False, (0, 0)
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if 0xD0 <= marker <= 0xD9 or marker == 0x01:  # markers without a length
            i += 2
            continue
        if marker in _JPEG_SOF:
            height = int.from_bytes(data[i + 5:i + 7], "big")
            width = int.from_bytes(data[i + 7:i + 9], "big")
            return True, (width, height)
        i += 2 + int.from_bytes(data[i + 2:i + 4], "big")
    return False, (0, 0)


def _compressed_size(buf: np.ndarray):
    """(ok, (width, height)) read from a PNG or JPEG header."""
    if buf[:8].tobytes() == b"\x89PNG\r\n\x1a\n" and buf.size >= 24:
        width = int.from_bytes(buf[16:20].tobytes(), "big")
        height = int.from_bytes(buf[20:24].tobytes(), "big")
        return True, (width, height)
    if buf[:2].tobytes() == b"\xff\xd8":
        return _jpeg_size(buf)
    return False, (0, 0)


def encode_image(rgb: np.ndarray, encoding: str = "rgb8") -> bytes:
    """Raw bytes of an RGB uint8 image in rgb8, bgr8, rgba8, bgra8 or mono8 (unpadded rows)."""
    key = encoding.lower()
    conversions = {"rgb8": None, "bgr8": cv2.COLOR_RGB2BGR, "rgba8": cv2.COLOR_RGB2RGBA,
                   "bgra8": cv2.COLOR_RGB2BGRA, "mono8": cv2.COLOR_RGB2GRAY}
    if key not in conversions:
        raise ImageDecodeError("unknown_encoding", f"cannot encode to '{encoding}'")
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    out = rgb if conversions[key] is None else cv2.cvtColor(rgb, conversions[key])
    return out.tobytes()


def encode_compressed(rgb: np.ndarray, format_name: str = "jpeg", quality: int = 95) -> bytes:
    """JPEG or PNG bytes of an RGB uint8 image, as a CompressedImage carries them."""
    ext = {"jpeg": ".jpg", "jpg": ".jpg", "png": ".png"}.get(format_name.lower())
    if ext is None:
        raise ImageDecodeError("unknown_encoding", f"cannot compress to '{format_name}'")
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if ext == ".jpg" else []
    ok, buf = cv2.imencode(ext, cv2.cvtColor(np.ascontiguousarray(rgb, dtype=np.uint8), cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise ImageDecodeError("bad_compressed", f"OpenCV failed to encode {format_name}")
    return buf.tobytes()
