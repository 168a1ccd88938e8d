"""Raw and compressed image decoding, including every failure the node must survive."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from eposenet_core.data.image_codec import (
    SUPPORTED_ENCODINGS,
    ImageDecodeError,
    decode_compressed,
    decode_image,
    encode_compressed,
    encode_image,
)

RNG = np.random.default_rng(0)
RGB = RNG.integers(0, 256, size=(6, 8, 3), dtype=np.uint8)


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "rgba8", "bgra8"])
def test_colour_encodings_round_trip_exactly(encoding):
    data = encode_image(RGB, encoding)
    bpp = len(data) // (6 * 8)
    assert np.array_equal(decode_image(encoding, 8, 6, 8 * bpp, False, data), RGB)


def test_mono8_is_replicated_to_three_channels():
    gray = RNG.integers(0, 256, size=(6, 8), dtype=np.uint8)
    out = decode_image("mono8", 8, 6, 8, False, gray.tobytes())
    assert out.shape == (6, 8, 3)
    assert all(np.array_equal(out[:, :, c], gray) for c in range(3))


@pytest.mark.parametrize("bigendian", [False, True])
def test_mono16_both_byte_orders(bigendian):
    values = np.array([[0, 257, 65535, 32896]], dtype=np.uint16)
    data = values.astype(">u2" if bigendian else "<u2").tobytes()
    out = decode_image("mono16", 4, 1, 8, bigendian, data)
    assert out[0, :, 0].tolist() == [0, 1, 255, 128]


def test_mono16_wrong_byte_order_gives_different_pixels():
    values = np.array([[257 * 3, 256]], dtype=np.uint16)
    little = decode_image("mono16", 2, 1, 4, False, values.astype("<u2").tobytes())
    swapped = decode_image("mono16", 2, 1, 4, True, values.astype("<u2").tobytes())
    assert not np.array_equal(little, swapped)


def yuv422(rgb, order):
    """Pack RGB into UYVY or YUYV, video-range BT.601 (what OpenCV's decoder inverts, up to rounding)."""
    r, g, b = (rgb[..., i].astype(np.float64) for i in range(3))
    y = 16 + 0.257 * r + 0.504 * g + 0.098 * b
    u = 128 - 0.148 * r - 0.291 * g + 0.439 * b
    v = 128 + 0.439 * r - 0.368 * g - 0.071 * b
    u2 = (u[:, 0::2] + u[:, 1::2]) / 2
    v2 = (v[:, 0::2] + v[:, 1::2]) / 2
    out = np.zeros(rgb.shape[:2] + (2,), dtype=np.float64)
    if order == "uyvy":
        out[:, 0::2, 0], out[:, 1::2, 0] = u2, v2
        out[:, :, 1] = y
    else:
        out[:, :, 0] = y
        out[:, 0::2, 1], out[:, 1::2, 1] = u2, v2
    return np.clip(np.round(out), 0, 255).astype(np.uint8).tobytes()


@pytest.mark.parametrize("encoding,order", [("yuv422", "uyvy"), ("yuv422_yuy2", "yuyv")])
def test_yuv422_variants(encoding, order):
    flat = np.tile(np.array([200, 120, 40], dtype=np.uint8), (4, 8, 1))  # flat colour: no chroma blur
    out = decode_image(encoding, 8, 4, 16, False, yuv422(flat, order))
    assert np.abs(out.astype(int) - flat.astype(int)).max() <= 3
    other = "yuv422_yuy2" if encoding == "yuv422" else "yuv422"
    assert np.abs(decode_image(other, 8, 4, 16, False, yuv422(flat, order)).astype(int) - flat).max() > 20


def test_padded_step_gives_the_same_image():
    row = 8 * 3
    padded = np.zeros((6, row + 10), dtype=np.uint8)
    padded[:, :row] = RGB.reshape(6, row)
    padded[:, row:] = 77
    assert np.array_equal(decode_image("rgb8", 8, 6, row + 10, False, padded.tobytes()), RGB)


def test_accepts_array_and_list_payloads():
    import array
    data = encode_image(RGB, "rgb8")
    assert np.array_equal(decode_image("rgb8", 8, 6, 24, False, array.array("B", data)), RGB)
    assert np.array_equal(decode_image("rgb8", 8, 6, 24, False, list(data)), RGB)


@pytest.mark.parametrize("kwargs,reason", [
    (dict(encoding="bayer_rggb8"), "unknown_encoding"),
    (dict(data=b"\x00" * 10), "short_data"),
    (dict(width=0), "zero_size"),
    (dict(height=0), "zero_size"),
    (dict(step=10), "bad_step"),
    (dict(max_pixels=47), "too_large"),
])
def test_bad_frames_name_their_reason(kwargs, reason):
    args = dict(encoding="rgb8", width=8, height=6, step=24, is_bigendian=False, data=encode_image(RGB))
    args.update(kwargs)
    with pytest.raises(ImageDecodeError) as info:
        decode_image(args["encoding"], args["width"], args["height"], args["step"], args["is_bigendian"],
                     args["data"], args.get("max_pixels"))
    assert info.value.reason == reason


def test_compressed_png_is_lossless_and_jpeg_close():
    assert np.array_equal(decode_compressed("png", encode_compressed(RGB, "png")), RGB)
    smooth = np.tile(np.linspace(0, 255, 32, dtype=np.uint8)[None, :, None], (16, 1, 3))
    jpeg = decode_compressed("jpeg", encode_compressed(smooth, "jpeg"))
    assert np.abs(jpeg.astype(int) - smooth).mean() < 4


@pytest.mark.parametrize("data", [b"", b"not an image", b"\xff\xd8\xff" + b"\x00" * 20])
def test_undecodable_compressed_bytes(data):
    with pytest.raises(ImageDecodeError) as info:
        decode_compressed("jpeg", data)
    assert info.value.reason == "bad_compressed"


def test_compressed_frame_over_the_pixel_limit_is_rejected():
    with pytest.raises(ImageDecodeError) as info:
        decode_compressed("png", encode_compressed(RGB, "png"), max_pixels=10)
    assert info.value.reason == "too_large"


@settings(max_examples=150, deadline=None)
@given(encoding=st.sampled_from(list(SUPPORTED_ENCODINGS) + ["bogus", "32FC1"]),
       width=st.integers(-2, 9), height=st.integers(-2, 9), extra_step=st.integers(-4, 6),
       length_delta=st.integers(-20, 20), bigendian=st.booleans(), seed=st.integers(0, 2**16))
def test_random_frames_decode_or_raise_the_codec_error(encoding, width, height, extra_step, length_delta,
                                                       bigendian, seed):
    rng = np.random.default_rng(seed)
    try:
        bpp = {"rgb8": 3, "bgr8": 3, "8uc3": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "8uc1": 1}.get(encoding, 2)
        step = max(width, 0) * bpp + extra_step
        n = max(step * max(height, 0) + length_delta, 0)
        out = decode_image(encoding, width, height, step, bigendian, rng.integers(0, 256, n, dtype=np.uint8).tobytes())
    except ImageDecodeError:
        return
    assert out.dtype == np.uint8 and out.shape == (height, width, 3)
