"""sensor_msgs/Image and CompressedImage <-> NumPy, with no cv_bridge (it breaks under NumPy 2).

The decoders take any object with the message's fields (rospy messages, rosbags messages), so
the live recorder, the bag importer and the ROS control node share them:

    rgb = color_to_rgb(msg)              # (H, W, 3) uint8 RGB, from rgb8/bgr8/rgba8/bgra8/mono8 or JPEG/PNG
    depth_mm = depth_to_millimetres(msg)  # (H, W) uint16 millimetres, 0 = invalid, from 16UC1/mono16/32FC1

and the encoders give the fields of a message to build (`Image(**fields)` in rospy):

    fields = color_image_fields(rgb, "bgr8")
    fields = depth_image_fields(depth_mm, "32FC1")
"""

from __future__ import annotations

import io

import numpy as np

from fusionnav.data.episodes import CameraIntrinsics
from fusionnav.errors import UserError

# encoding -> (channels in the message, indices that turn them into R, G, B)
COLOR_ENCODINGS = {
    "rgb8": (3, (0, 1, 2)),
    "bgr8": (3, (2, 1, 0)),
    "rgba8": (4, (0, 1, 2)),
    "bgra8": (4, (2, 1, 0)),
    "mono8": (1, (0, 0, 0)),
}
# encoding -> dtype of one pixel; 16UC1 / mono16 are millimetres (realsense-ros), 32FC1 metres
DEPTH_ENCODINGS = {"16UC1": np.dtype(np.uint16), "mono16": np.dtype(np.uint16), "32FC1": np.dtype(np.float32)}
MAX_DEPTH_MM = np.iinfo(np.uint16).max


class ImageError(UserError):
    """An image message that cannot be decoded: unsupported encoding or inconsistent size."""


def is_compressed(msg) -> bool:
    """True for sensor_msgs/CompressedImage (it has `format`, an Image has `encoding`)."""
    return hasattr(msg, "format") and not hasattr(msg, "encoding")


def image_to_array(msg, dtype: np.dtype, channels: int) -> np.ndarray:
    """The pixels of a sensor_msgs/Image as (H, W, channels) of `dtype`, honouring step and endianness."""
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    row_bytes = width * channels * dtype.itemsize
    if step < row_bytes:
        raise ImageError(f"{msg.encoding} image {width}x{height} has step {step} but a row needs {row_bytes} bytes")
    data = np.frombuffer(msg.data, dtype=np.uint8)
    if data.size < step * height:
        raise ImageError(
            f"{msg.encoding} image {width}x{height} needs {step * height} bytes of data but holds {data.size}"
        )
    rows = data[: step * height].reshape(height, step)[:, :row_bytes]
    pixel = dtype.newbyteorder(">" if msg.is_bigendian else "<")
    return np.ascontiguousarray(rows).view(pixel).reshape(height, width, channels).astype(dtype, copy=False)


def color_to_rgb(msg) -> np.ndarray:
    """Decode a color Image or CompressedImage to (H, W, 3) uint8 RGB."""
    if is_compressed(msg):
        return _decompress_rgb(msg)
    if msg.encoding not in COLOR_ENCODINGS:
        raise ImageError(
            f"color image encoding {msg.encoding!r} is not supported; publish one of {', '.join(COLOR_ENCODINGS)}"
        )
    channels, rgb_order = COLOR_ENCODINGS[msg.encoding]
    pixels = image_to_array(msg, np.dtype(np.uint8), channels)
    if channels == 3 and rgb_order == (0, 1, 2):
        return pixels  # rgb8 (realsense-ros' default) is already what we want
    rgb = np.empty((*pixels.shape[:2], 3), dtype=np.uint8)
    for out_channel, in_channel in enumerate(rgb_order):  # 3 strided copies: ~8x faster than fancy indexing
        rgb[:, :, out_channel] = pixels[:, :, in_channel]
    return rgb


def depth_to_millimetres(msg) -> np.ndarray:
    """Decode a depth Image to (H, W) uint16 millimetres; NaN, inf, <= 0 and beyond 65.535 m become 0."""
    if is_compressed(msg):
        raise ImageError(
            f"depth arrives as a CompressedImage ({msg.format!r}); record the raw depth topic "
            "(e.g. /camera/aligned_depth_to_color/image_raw), compressed depth is not supported"
        )
    if msg.encoding not in DEPTH_ENCODINGS:
        raise ImageError(
            f"depth image encoding {msg.encoding!r} is not supported; publish one of {', '.join(DEPTH_ENCODINGS)}"
        )
    pixels = image_to_array(msg, DEPTH_ENCODINGS[msg.encoding], 1)[:, :, 0]
    if pixels.dtype == np.uint16:
        return pixels
    depth_mm = np.nan_to_num(pixels.astype(np.float64) * 1000.0, nan=0.0, posinf=0.0, neginf=0.0)
    depth_mm = np.rint(depth_mm)
    depth_mm[(depth_mm <= 0) | (depth_mm > MAX_DEPTH_MM)] = 0
    return depth_mm.astype(np.uint16)


def _decompress_rgb(msg) -> np.ndarray:
    from PIL import Image as PILImage  # Pillow comes with matplotlib

    if "compressedDepth" in msg.format:
        raise ImageError(f"color arrives as compressed depth ({msg.format!r}); check the color topic")
    try:
        with PILImage.open(io.BytesIO(bytes(msg.data))) as picture:
            return np.asarray(picture.convert("RGB"), dtype=np.uint8).copy()
    except (OSError, ValueError, SyntaxError) as err:
        raise ImageError(f"compressed color image ({msg.format!r}) does not decode: {err}") from None


def _fields(pixels: np.ndarray, encoding: str) -> dict:
    height, width = pixels.shape[:2]
    data = np.ascontiguousarray(pixels, dtype=pixels.dtype.newbyteorder("<")).tobytes()
    return {
        "height": height,
        "width": width,
        "encoding": encoding,
        "is_bigendian": 0,
        "step": len(data) // height if height else 0,
        "data": data,
    }


def color_image_fields(rgb: np.ndarray, encoding: str = "rgb8") -> dict:
    """The sensor_msgs/Image fields (no header) for an (H, W, 3) uint8 RGB image in rgb8 or bgr8."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ImageError(f"color image is {rgb.shape} {rgb.dtype}; expected (H, W, 3) uint8 RGB")
    if encoding not in ("rgb8", "bgr8"):
        raise ImageError(f"color images encode as rgb8 or bgr8, not {encoding!r}")
    return _fields(rgb if encoding == "rgb8" else rgb[:, :, ::-1], encoding)


def depth_image_fields(depth_mm: np.ndarray, encoding: str = "16UC1") -> dict:
    """The sensor_msgs/Image fields (no header) for (H, W) uint16 millimetres as 16UC1, or 32FC1 metres (0 -> NaN)."""
    if depth_mm.ndim != 2 or depth_mm.dtype != np.uint16:
        raise ImageError(f"depth image is {depth_mm.shape} {depth_mm.dtype}; expected (H, W) uint16 millimetres")
    if encoding == "16UC1":
        return _fields(depth_mm, encoding)
    if encoding == "32FC1":
        depth_m = depth_mm.astype(np.float32) / 1000.0
        depth_m[depth_mm == 0] = np.nan
        return _fields(depth_m, encoding)
    raise ImageError(f"depth images encode as 16UC1 or 32FC1, not {encoding!r}")


def camera_info_to_intrinsics(msg) -> CameraIntrinsics | None:
    """Pinhole intrinsics from sensor_msgs/CameraInfo (ROS 1 `K` or ROS 2 `k`); None if uncalibrated."""
    k = np.asarray(msg.K if hasattr(msg, "K") else msg.k, dtype=np.float64).reshape(-1)
    if k.size != 9 or k[0] <= 0 or k[4] <= 0:
        return None
    return CameraIntrinsics(
        width=int(msg.width), height=int(msg.height), fx=float(k[0]), fy=float(k[4]), cx=float(k[2]), cy=float(k[5])
    )
