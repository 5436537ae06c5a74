"""The serial base driver against real pseudo-terminals.

Every protocol test runs against two peers: the Python emulator (`fusionnav.robot.base_emulator`)
and the Arduino sketch itself, firmware/fusionnav_base/fusionnav_base.ino, compiled for the host
with g++ against the small Arduino stand-in in firmware/host/ (skipped where g++ is missing).
"""

import os
import shutil
import signal
import subprocess
import threading
import time
import tty
from pathlib import Path

import numpy as np
import pytest

from fusionnav.errors import UserError
from fusionnav.robot.base import STOP, BaseLostError, DriveCommand
from fusionnav.robot.base_emulator import EmulatedBase
from fusionnav.robot.frames import LatestFrame
from fusionnav.robot.loop import ControlLoop, LoopConfig
from fusionnav.robot.serial_base import SerialBase

FIRMWARE = Path(__file__).resolve().parents[1] / "firmware"
MAX_WHEEL_RADPS = 12.0
PWM_PINS = {"left": (5, 7, 8), "right": (6, 9, 10)}  # (pwm, in1, in2) as in the sketch


def drive(left, right):
    return DriveCommand(0.1, 0.0, left, right)


class EmulatorPeer:
    def __init__(self):
        self.base = EmulatedBase(max_wheel_radps=MAX_WHEEL_RADPS)
        self.port = self.base.port

    def wheels(self):
        return self.base.wheel_radps

    def hang(self):
        self.base.responding = False

    def wake(self):
        self.base.responding = True

    def disconnect(self):
        self.base.disconnect()

    close = disconnect


class FirmwarePeer:
    """The compiled sketch on the master side of a pty; pin writes are logged to a file."""

    def __init__(self, binary, log_path):
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self._log_path = log_path
        with open(log_path, "w") as log:
            self._process = subprocess.Popen([binary], stdin=self._master, stdout=self._master, stderr=log)
        self._open = True

    def wheels(self):
        time.sleep(0.02)  # let the sketch's loop() finish writing its pins
        pins = {}
        for line in Path(self._log_path).read_text().splitlines():
            _, pin, value = line.split()
            pins[int(pin)] = int(value)
        result = []
        for pwm, in1, in2 in PWM_PINS.values():
            sign = 1 if pins.get(in1) else -1 if pins.get(in2) else 0
            result.append(sign * pins.get(pwm, 0) / 255 * MAX_WHEEL_RADPS)
        return tuple(result)

    def hang(self):
        self._process.send_signal(signal.SIGSTOP)

    def wake(self):
        self._process.send_signal(signal.SIGCONT)

    def disconnect(self):
        if not self._open:
            return
        self._open = False
        self._process.send_signal(signal.SIGCONT)
        self._process.terminate()
        self._process.wait(timeout=5)
        os.close(self._master)
        os.close(self._slave)

    close = disconnect


@pytest.fixture(scope="module")
def firmware_binary(tmp_path_factory):
    compiler = shutil.which("g++")
    if compiler is None:
        pytest.skip("g++ is not installed; cannot build the firmware for the host")
    binary = tmp_path_factory.mktemp("firmware") / "fusionnav_base"
    subprocess.run(
        [
            compiler,
            "-std=c++17",
            "-Wall",
            "-Werror",
            "-I",
            str(FIRMWARE / "host"),
            str(FIRMWARE / "host" / "host_main.cpp"),
            "-x",
            "c++",
            str(FIRMWARE / "fusionnav_base" / "fusionnav_base.ino"),
            "-o",
            str(binary),
        ],
        check=True,
        capture_output=True,
    )
    return binary


@pytest.fixture(params=["emulator", "firmware"])
def peer(request, tmp_path):
    if request.param == "emulator":
        made = EmulatorPeer()
    else:
        made = FirmwarePeer(request.getfixturevalue("firmware_binary"), tmp_path / "pins.log")
    yield made
    made.close()


@pytest.fixture
def serial_base(peer):
    base = SerialBase(peer.port, ack_timeout_s=0.1)
    yield base
    base.close()


def test_base_applies_wheel_velocities_and_acknowledges(peer, serial_base):
    assert serial_base.send(drive(3.0, -1.5))
    left, right = peer.wheels()
    assert left == pytest.approx(3.0, abs=MAX_WHEEL_RADPS / 255) and right == pytest.approx(-1.5, abs=0.05)


def test_stop_zeroes_both_wheels(peer, serial_base):
    serial_base.send(drive(2.0, 2.0))
    assert serial_base.send(STOP)
    assert peer.wheels() == (0.0, 0.0)


def test_out_of_range_command_is_rejected_and_stops_the_motors(peer, serial_base):
    serial_base.send(drive(2.0, 2.0))
    assert not serial_base.send(drive(MAX_WHEEL_RADPS + 1, 0.0))
    assert serial_base.rejections == 1 and peer.wheels() == (0.0, 0.0)


def test_base_stops_its_motors_when_commands_stop_arriving(peer, serial_base):
    serial_base.send(drive(2.0, 2.0))
    assert peer.wheels() != (0.0, 0.0)
    time.sleep(0.75)  # the firmware's command timeout is 0.5 s
    assert peer.wheels() == (0.0, 0.0)
    assert serial_base.send(drive(1.0, 1.0))  # the pending 'T' line does not confuse the next ack


def test_silent_base_is_reported_within_the_ack_timeout_and_answers_again(peer, serial_base):
    peer.hang()
    started = time.monotonic()
    assert not serial_base.send(drive(1.0, 1.0))
    assert time.monotonic() - started < 0.3
    peer.wake()
    time.sleep(0.05)
    assert serial_base.send(STOP)  # late acks of older lines are not taken for this one


def test_pulled_cable_raises_base_lost_error(peer, serial_base):
    peer.disconnect()
    with pytest.raises(BaseLostError, match="is gone"):
        for _ in range(3):
            serial_base.send(drive(1.0, 1.0))


def test_opening_a_missing_port_fails_in_one_sentence():
    with pytest.raises(UserError, match="cannot open serial port /dev/nonexistent-fusionnav"):
        SerialBase("/dev/nonexistent-fusionnav")


def test_opening_gives_up_when_no_base_answers():
    master, slave = os.openpty()
    try:
        started = time.monotonic()
        with pytest.raises(UserError, match="no fusionnav base answered"):
            SerialBase(os.ttyname(slave), ready_timeout_s=0.3)
        assert time.monotonic() - started < 1.0
    finally:
        os.close(master)
        os.close(slave)


def test_control_loop_over_serial_stops_a_hung_board_and_resumes():
    emulator = EmulatedBase()
    base = SerialBase(emulator.port, ack_timeout_s=0.03)
    source = LatestFrame()
    loop = ControlLoop(source, lambda color, depth, scale: 0.2, base, config=LoopConfig(rate_hz=20))
    stop = threading.Event()

    def camera():
        while not stop.wait(0.02):
            source.put(np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), np.uint16), 0.001, time.monotonic())

    def faults():
        time.sleep(0.3)
        emulator.responding = False
        time.sleep(0.3)
        emulator.responding = True

    threads = [threading.Thread(target=camera), threading.Thread(target=faults)]
    for thread in threads:
        thread.start()
    ticks = []
    try:
        loop.run(duration_s=1.2, on_tick=ticks.append)
    finally:
        stop.set()
        for thread in threads:
            thread.join()
        base.close()
        emulator.close()
    kinds = [t.fault for t in ticks]
    assert "base_silent" in kinds
    resumed = kinds[len(kinds) - 1 - kinds[::-1].index("base_silent") :]
    assert resumed[-1] is None  # the fault cleared by the end
    assert emulator.received[-1][1].startswith("S ")  # the run ended with a stop
    assert loop.watchdog.stops >= 1
