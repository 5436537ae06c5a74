"""The serial base driver: wheel velocities to the Arduino in firmware/, line protocol v1.

The protocol is documented in firmware/PROTOCOL.md: one `V <seq> <left> <right>` line per
control period, acknowledged by `A <seq>`; `S <seq>` stops; `H <seq>` pings.
"""

from __future__ import annotations

import logging
import time

from fusionnav.errors import UserError
from fusionnav.robot.base import STOP, BaseLostError, DriveCommand

log = logging.getLogger("fusionnav.robot")

BAUDRATE = 115200
PROTOCOL_VERSION = 1
_READ_SLICE_S = 0.005  # how long one read waits; the ack deadline is kept by the loop around it


def _import_serial():
    try:
        import serial
    except ImportError:
        raise UserError("pyserial is not installed; pip install 'fusionnav[runtime]'") from None
    return serial


class SerialBase:
    """A base on a serial port. `send` returns True when the base acknowledged the command.

    Opening waits up to `ready_timeout_s` for the board to answer a ping (most Arduinos reboot
    when the port opens). A port that disappears raises BaseLostError.
    """

    def __init__(self, port: str, baudrate: int = BAUDRATE, ack_timeout_s: float = 0.05, ready_timeout_s: float = 3.0):
        serial = _import_serial()
        self._errors = (serial.SerialException, OSError)
        self.port = port
        self.ack_timeout_s = ack_timeout_s
        try:
            self._serial = serial.Serial(port, baudrate, timeout=_READ_SLICE_S, write_timeout=0.5)
        except self._errors as err:
            raise UserError(f"cannot open serial port {port} ({err}); check the cable and --port") from None
        self._buffer = bytearray()
        self._seq = 0
        self.max_wheel_radps: float | None = None  # from the board's READY line, when it was seen
        self.rejections = 0
        try:
            self._wait_ready(ready_timeout_s)
        except BaseException:
            self._serial.close()
            raise

    def _wait_ready(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._request("H", min(0.25, max(0.0, deadline - time.monotonic()))):
                return
        raise UserError(
            f"no fusionnav base answered on {self.port} within {timeout_s:g} s; "
            "is firmware/fusionnav_base flashed and the baud rate 115200?"
        )

    def send(self, command: DriveCommand) -> bool:
        if command.is_stop:
            return self._request("S", self.ack_timeout_s)
        return self._request(
            "V", self.ack_timeout_s, f" {command.left_wheel_radps:.4f} {command.right_wheel_radps:.4f}"
        )

    def _request(self, verb: str, timeout_s: float, arguments: str = "") -> bool:
        self._seq = (self._seq + 1) % 65536
        seq = str(self._seq)
        self._write(f"{verb} {seq}{arguments}\n".encode("ascii"))
        deadline = time.monotonic() + timeout_s
        while True:
            for line in self._read_lines():
                fields = line.split()
                if fields[:2] == ["A", seq]:
                    return True
                if fields[:2] == ["E", seq]:
                    self.rejections += 1
                    log.warning(
                        "base on %s rejected %r: %s",
                        self.port,
                        f"{verb} {seq}{arguments}",
                        " ".join(fields[2:]) or "no reason given",
                    )
                    return False
                self._note(fields)
            if time.monotonic() >= deadline:
                return False

    def _note(self, fields: list[str]) -> None:
        if fields[:2] == ["READY", "fusionnav-base"] and len(fields) >= 4:
            if fields[2] != str(PROTOCOL_VERSION):
                raise UserError(
                    f"the base on {self.port} speaks protocol {fields[2]}, this fusionnav speaks "
                    f"{PROTOCOL_VERSION}; flash firmware/fusionnav_base from this release"
                )
            self.max_wheel_radps = float(fields[3])
        elif fields == ["T"]:
            log.warning("base on %s: its command timeout stopped the motors", self.port)

    def _write(self, payload: bytes) -> None:
        try:
            self._serial.write(payload)
        except self._errors as err:
            raise BaseLostError(
                f"serial port {self.port} is gone ({err}); the base stops by its own command timeout"
            ) from None

    def _read_lines(self) -> list[str]:
        try:
            chunk = self._serial.read(max(1, self._serial.in_waiting))
        except self._errors as err:
            raise BaseLostError(
                f"serial port {self.port} is gone ({err}); the base stops by its own command timeout"
            ) from None
        self._buffer += chunk
        lines = []
        while (end := self._buffer.find(b"\n")) >= 0:
            raw = bytes(self._buffer[:end]).decode("ascii", errors="replace").strip()
            del self._buffer[: end + 1]
            if raw:
                lines.append(raw)
        return lines

    def close(self) -> None:
        if not self._serial.is_open:
            return
        try:
            self.send(STOP)
        except BaseLostError:
            pass
        finally:
            self._serial.close()
