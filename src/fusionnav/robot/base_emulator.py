"""A stand-in for the Arduino base: firmware/fusionnav_base's protocol, in Python, on a pseudo-terminal.

`EmulatedBase().port` is a real serial device path (a pty) that `SerialBase` opens like the
board's; use it to try `fusionnav drive` on a desk (`--port emulator`) and to test the driver.
It keeps the firmware's rules: the same replies, the range check, and the command timeout.
Faults can be injected: `responding = False` makes it drop every line unanswered (a hung board),
`disconnect()` closes the line (a pulled cable).
"""

from __future__ import annotations

import math
import os
import select
import threading
import time
import tty

PROTOCOL_VERSION = 1
MAX_LINE = 47


class EmulatedBase:
    def __init__(self, max_wheel_radps: float = 12.0, command_timeout_s: float = 0.5):
        self.max_wheel_radps = max_wheel_radps
        self.command_timeout_s = command_timeout_s
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self.responding = True
        self.wheel_radps = (0.0, 0.0)  # (left, right) the motors are driven at now
        self.received: list[tuple[float, str]] = []  # (time.monotonic(), line) of every line read
        self.applied: list[tuple[float, float, float]] = []  # (time.monotonic(), left, right) per accepted V/S
        self.timeouts = 0
        self._last_drive_s: float | None = None
        self._buffer = bytearray()
        self._too_long = False
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._serve, name="emulated-base", daemon=True)
        self._reply(f"READY fusionnav-base {PROTOCOL_VERSION} {max_wheel_radps:g}")
        self._thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], 0.01)
                chunk = os.read(self._master, 4096) if ready else b""
            except (OSError, ValueError):
                return
            for byte in chunk.replace(b"\r", b""):
                if byte == ord("\n"):
                    self._end_line()
                elif len(self._buffer) < MAX_LINE:
                    self._buffer.append(byte)
                else:
                    self._too_long = True
            self._check_timeout()

    def _end_line(self) -> None:
        line = self._buffer.decode("ascii", errors="replace")
        too_long, self._too_long = self._too_long, False
        self._buffer.clear()
        with self._lock:
            self.received.append((time.monotonic(), line))
        if not self.responding or not (line or too_long):
            return
        if too_long:
            return self._reject("-", "toolong")
        fields = line.split(" ")
        fields = [f for f in fields if f]
        if len(fields) < 2 or len(fields[0]) != 1 or not fields[1].isdigit() or int(fields[1]) > 65535:
            return self._reject("-", "syntax")
        verb, seq, args = fields[0], fields[1], fields[2:]
        if verb == "H" and not args:
            return self._reply(f"A {int(seq)}")
        if verb == "S" and not args:
            self._drive(0.0, 0.0)
            return self._reply(f"A {int(seq)}")
        if verb == "V" and len(args) == 2:
            try:
                left, right = float(args[0]), float(args[1])
            except ValueError:
                return self._reject(seq, "syntax")
            if math.isnan(left) or math.isnan(right):
                return self._reject(seq, "syntax")
            if abs(left) > self.max_wheel_radps or abs(right) > self.max_wheel_radps:
                return self._reject(seq, "range")
            self._drive(left, right)
            self._last_drive_s = time.monotonic()
            return self._reply(f"A {int(seq)}")
        self._reject(seq, "syntax")

    def _reject(self, seq: str, reason: str) -> None:
        self._drive(0.0, 0.0)
        self._reply(f"E {seq} {reason}")

    def _drive(self, left: float, right: float) -> None:
        with self._lock:
            self.wheel_radps = (left, right)
            self.applied.append((time.monotonic(), left, right))

    def _check_timeout(self) -> None:
        if self._last_drive_s is not None and time.monotonic() - self._last_drive_s > self.command_timeout_s:
            self._last_drive_s = None
            if self.wheel_radps != (0.0, 0.0):
                self._drive(0.0, 0.0)
                self.timeouts += 1
                self._reply("T")

    def _reply(self, line: str) -> None:
        try:
            os.write(self._master, (line + "\n").encode("ascii"))
        except OSError:
            pass

    def disconnect(self) -> None:
        """Pull the cable: the host's next read or write on `port` fails."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=1.0)
        os.close(self._master)
        os.close(self._slave)

    close = disconnect

    def __enter__(self) -> EmulatedBase:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
