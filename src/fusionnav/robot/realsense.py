"""A live Intel RealSense (D415) as a frame source: color + depth aligned to color, on a thread.

A background thread waits for each frameset, aligns depth to the color image and puts the pair
into a one-slot mailbox; the control loop takes the newest. If the camera stops delivering
(unplugged, USB error) the thread marks the source dead and the loop stops the base.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from fusionnav.errors import UserError
from fusionnav.robot.frames import Frame, LatestFrame


def _import_realsense():
    try:
        import pyrealsense2 as rs
    except ImportError as err:
        raise UserError(
            f"pyrealsense2 is unavailable ({err}); pip install 'fusionnav[realsense]' and apt-get install libusb-1.0-0"
        ) from None
    return rs


class RealSenseSource:
    """Streams `width`x`height` RGB + Z16 at `fps` from the first camera (or the one with `serial_number`)."""

    def __init__(
        self,
        width: int = 640,
        height: int = 480,
        fps: int = 30,
        serial_number: str | None = None,
        frame_timeout_ms: int = 1000,
    ):
        rs = _import_realsense()
        devices = rs.context().query_devices()
        serials = [d.get_info(rs.camera_info.serial_number) for d in devices]
        if not serials:
            raise UserError(
                "no RealSense camera found; plug the D415 into a USB 3 port and check it with rs-enumerate-devices"
            )
        if serial_number is not None and serial_number not in serials:
            raise UserError(f"no RealSense camera with serial number {serial_number}; found {', '.join(serials)}")
        config = rs.config()
        if serial_number is not None:
            config.enable_device(serial_number)
        config.enable_stream(rs.stream.color, width, height, rs.format.rgb8, fps)
        config.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
        self._pipeline = rs.pipeline()
        try:
            profile = self._pipeline.start(config)
        except RuntimeError as err:
            raise UserError(
                f"the RealSense camera cannot stream {width}x{height} at {fps} fps ({err}); "
                "pick a mode rs-enumerate-devices lists"
            ) from None
        self.depth_scale_m = float(profile.get_device().first_depth_sensor().get_depth_scale())
        self._align = rs.align(rs.stream.color)
        self._frame_timeout_ms = frame_timeout_ms
        self._mailbox = LatestFrame()
        self._running = threading.Event()
        self._running.set()
        self._thread = threading.Thread(target=self._capture, name="realsense", daemon=True)
        self._thread.start()

    def _capture(self) -> None:
        while self._running.is_set():
            try:
                frames = self._align.process(self._pipeline.wait_for_frames(self._frame_timeout_ms))
            except RuntimeError as err:
                if self._running.is_set():
                    self._mailbox.fail(f"the RealSense camera stopped delivering frames ({err}); check its USB cable")
                return
            arrived = time.monotonic()
            color, depth = frames.get_color_frame(), frames.get_depth_frame()
            if not color or not depth:
                continue
            self._mailbox.put(
                np.asanyarray(color.get_data()).copy(),
                np.asanyarray(depth.get_data()).copy(),
                self.depth_scale_m,
                arrived,
            )

    def latest(self) -> Frame | None:
        return self._mailbox.latest()

    def close(self) -> None:
        if not self._running.is_set():
            return
        self._running.clear()
        self._thread.join(timeout=2 * self._frame_timeout_ms / 1000)
        try:
            self._pipeline.stop()
        except RuntimeError:
            pass
