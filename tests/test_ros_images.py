"""sensor_msgs/Image and CompressedImage decoding, with plain objects standing in for messages."""

from __future__ import annotations

import io
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image as PILImage

from fusionnav.ros.images import (
    ImageError,
    camera_info_to_intrinsics,
    color_image_fields,
    color_to_rgb,
    depth_image_fields,
    depth_to_millimetres,
)


def image_msg(**fields):
    return SimpleNamespace(**fields)


def random_rgb(height=5, width=7, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8"])
def test_color_round_trips_through_rgb8_and_bgr8(encoding):
    rgb = random_rgb()
    assert np.array_equal(color_to_rgb(image_msg(**color_image_fields(rgb, encoding))), rgb)


def test_bgr8_bytes_are_blue_green_red():
    rgb = np.array([[[10, 20, 30]]], dtype=np.uint8)
    assert color_image_fields(rgb, "bgr8")["data"] == bytes([30, 20, 10])


def test_rgba8_bgra8_and_mono8_decode_to_rgb():
    pixel = [1, 2, 3, 255]
    assert color_to_rgb(
        image_msg(height=1, width=1, encoding="rgba8", is_bigendian=0, step=4, data=bytes(pixel))
    ).tolist() == [[[1, 2, 3]]]
    assert color_to_rgb(
        image_msg(height=1, width=1, encoding="bgra8", is_bigendian=0, step=4, data=bytes(pixel))
    ).tolist() == [[[3, 2, 1]]]
    assert color_to_rgb(
        image_msg(height=1, width=1, encoding="mono8", is_bigendian=0, step=1, data=bytes([9]))
    ).tolist() == [[[9, 9, 9]]]


def test_row_padding_in_step_is_skipped():
    rgb = random_rgb(3, 2)
    padded = b"".join(row.tobytes() + b"\xee" * 4 for row in rgb)
    msg = image_msg(height=3, width=2, encoding="rgb8", is_bigendian=0, step=2 * 3 + 4, data=padded)
    assert np.array_equal(color_to_rgb(msg), rgb)


def test_16uc1_is_millimetres_in_either_byte_order():
    depth = np.array([[0, 1, 1234], [65535, 500, 7]], dtype=np.uint16)
    assert np.array_equal(depth_to_millimetres(image_msg(**depth_image_fields(depth, "16UC1"))), depth)
    big = image_msg(height=2, width=3, encoding="16UC1", is_bigendian=1, step=6, data=depth.astype(">u2").tobytes())
    assert np.array_equal(depth_to_millimetres(big), depth)


def test_32fc1_metres_become_millimetres_and_invalid_values_become_zero():
    metres = np.array([[1.2344, 0.0, -1.0, np.nan, np.inf, 70.0, 0.0004, 0.5]], dtype=np.float32)
    msg = image_msg(height=1, width=8, encoding="32FC1", is_bigendian=0, step=32, data=metres.tobytes())
    assert depth_to_millimetres(msg).tolist() == [[1234, 0, 0, 0, 0, 0, 0, 500]]


def test_depth_32fc1_fields_round_trip_with_holes():
    depth = np.array([[0, 300, 4000]], dtype=np.uint16)
    fields = depth_image_fields(depth, "32FC1")
    assert np.isnan(np.frombuffer(fields["data"], np.float32)[0])
    assert np.array_equal(depth_to_millimetres(image_msg(**fields)), depth)


@pytest.mark.parametrize("fmt", ["JPEG", "PNG"])
def test_compressed_color_decodes_to_rgb(fmt):
    rgb = np.zeros((16, 16, 3), dtype=np.uint8)
    rgb[:, :8] = (200, 30, 10)
    out = io.BytesIO()
    PILImage.fromarray(rgb).save(out, format=fmt)
    decoded = color_to_rgb(SimpleNamespace(format=f"rgb8; {fmt.lower()} compressed bgr8", data=out.getvalue()))
    assert decoded.shape == (16, 16, 3)
    left, right = decoded[:, :4].reshape(-1, 3).mean(axis=0), decoded[:, 12:].reshape(-1, 3).mean(axis=0)
    assert np.abs(left - (200, 30, 10)).max() < 8 and right.max() < 8  # JPEG is lossy, channel order is not


def test_unsupported_encodings_name_the_supported_ones():
    with pytest.raises(ImageError, match="'yuv422' is not supported; publish one of rgb8, bgr8"):
        color_to_rgb(image_msg(height=1, width=1, encoding="yuv422", is_bigendian=0, step=2, data=b"\0\0"))
    with pytest.raises(ImageError, match="depth image encoding 'rgb8' is not supported"):
        depth_to_millimetres(image_msg(height=1, width=1, encoding="rgb8", is_bigendian=0, step=3, data=b"\0\0\0"))
    with pytest.raises(ImageError, match="compressed depth is not supported"):
        depth_to_millimetres(SimpleNamespace(format="16UC1; compressedDepth", data=b""))


def test_short_data_and_bad_compressed_bytes_are_image_errors():
    with pytest.raises(ImageError, match="needs 24 bytes of data but holds 23"):
        color_to_rgb(image_msg(height=2, width=4, encoding="rgb8", is_bigendian=0, step=12, data=bytes(23)))
    with pytest.raises(ImageError, match="step 5 but a row needs 12 bytes"):
        color_to_rgb(image_msg(height=2, width=4, encoding="rgb8", is_bigendian=0, step=5, data=bytes(24)))
    with pytest.raises(ImageError, match="does not decode"):
        color_to_rgb(SimpleNamespace(format="jpeg", data=b"not a jpeg"))


def test_camera_info_gives_intrinsics_from_ros1_K_or_ros2_k():
    k = [615.0, 0, 320.5, 0, 616.0, 240.5, 0, 0, 1]
    ros1 = camera_info_to_intrinsics(SimpleNamespace(width=640, height=480, K=k))
    ros2 = camera_info_to_intrinsics(SimpleNamespace(width=640, height=480, k=np.array(k)))
    assert ros1 == ros2
    assert (ros1.fx, ros1.fy, ros1.cx, ros1.cy, ros1.width, ros1.height) == (615.0, 616.0, 320.5, 240.5, 640, 480)
    assert camera_info_to_intrinsics(SimpleNamespace(width=640, height=480, K=[0.0] * 9)) is None
