"""The watchdog against each fault, in real time: the loop at 5 Hz, a 30 Hz camera, the serial driver and
the emulated board. Each test measures when the board's motors went to zero after the fault began and
checks that no non-zero command reached them from then until the fault cleared."""

import math
import threading
import time

import numpy as np
import pytest

from fusionnav.robot.base_emulator import EmulatedBase
from fusionnav.robot.frames import LatestFrame
from fusionnav.robot.loop import ControlLoop, LoopConfig
from fusionnav.robot.serial_base import SerialBase

RATE_HZ = 5.0
PERIOD_S = 1 / RATE_HZ
FRAME_TIMEOUT_S = 0.5
CAMERA_HZ = 30.0
HEALTHY_S = 0.6  # every fault begins after this long of normal driving
OUTPUT_RADPS = 0.2
LATE_OUTPUT_RADPS = -0.7  # what a hung or slow policy answers at last: it must never reach the wheels


class FaultyPolicy:
    """Answers OUTPUT_RADPS until `fault_at_s`, then hangs `delay_s` per call (once, or on every call)
    or answers `output_radps`; remembers when its first faulty call began."""

    def __init__(self, fault_at_s, delay_s=0.0, every_call=False, output_radps=LATE_OUTPUT_RADPS):
        self.fault_at_s = fault_at_s
        self.delay_s = delay_s
        self.every_call = every_call
        self.output_radps = output_radps
        self.fault_began_s = None

    def __call__(self, color, depth, depth_scale_m):
        now = time.monotonic()
        if now < self.fault_at_s or (self.fault_began_s is not None and not self.every_call):
            return OUTPUT_RADPS
        if self.fault_began_s is None:
            self.fault_began_s = now
        time.sleep(self.delay_s)
        return self.output_radps


def drive_through(policy_for, duration_s, camera_stops_after_s=None):
    """Run the loop for `duration_s`; `policy_for(start_s)` builds the policy. Returns (policy, ticks,
    applied (time, left, right) on the board, the last frame's capture time, the wheel speeds of a
    LATE_OUTPUT_RADPS command)."""
    emulator = EmulatedBase()
    base = SerialBase(emulator.port, ack_timeout_s=0.05)
    source = LatestFrame()
    started = time.monotonic()
    policy = policy_for(started)
    loop = ControlLoop(source, policy, base, config=LoopConfig(rate_hz=RATE_HZ, frame_timeout_s=FRAME_TIMEOUT_S))
    stop = threading.Event()
    last_frame = [None]

    def camera():
        while not stop.wait(1 / CAMERA_HZ):
            now = time.monotonic()
            if camera_stops_after_s is None or now - started < camera_stops_after_s:
                source.put(np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), np.uint16), 0.001, now)
                last_frame[0] = now

    producer = threading.Thread(target=camera)
    producer.start()
    ticks = []
    try:
        loop.run(duration_s=duration_s, on_tick=ticks.append)
    finally:
        stop.set()
        producer.join()
        base.close()
        emulator.close()
    late = loop.command_for(LATE_OUTPUT_RADPS)
    return policy, ticks, list(emulator.applied), last_frame[0], (late.left_wheel_radps, late.right_wheel_radps)


def time_to_zero(applied, fault_s, cleared_s=math.inf):
    """Seconds from `fault_s` to the first zero the board applied; asserts nothing else was applied until `cleared_s`."""
    after = [(t, left, right) for t, left, right in applied if fault_s <= t < cleared_s]
    assert after, "the board received nothing after the fault"
    moving = [(round(t - fault_s, 3), left, right) for t, left, right in after if (left, right) != (0.0, 0.0)]
    assert moving == [], "non-zero commands reached the wheels after the fault"
    return after[0][0] - fault_s


def test_a_hung_policy_stops_the_base_at_its_deadline_and_its_late_answer_is_never_applied():
    policy, ticks, applied, _, late_wheels = drive_through(
        lambda start: FaultyPolicy(start + HEALTHY_S, delay_s=3.0), duration_s=HEALTHY_S + 3.6
    )
    hang_ends_s = policy.fault_began_s + 3.0
    assert time_to_zero(applied, policy.fault_began_s, hang_ends_s) <= PERIOD_S + 0.05
    assert not any((left, right) == late_wheels for _, left, right in applied)
    resumed = [t for t in ticks if t.time_s > hang_ends_s and t.fault is None]
    assert resumed and all(t.latency_s < PERIOD_S for t in resumed)  # from fresh frames, not the 3 s old one
    assert "slow_policy" in {t.fault for t in ticks}


def test_a_policy_slower_than_the_period_never_drives():
    policy, ticks, applied, _, late_wheels = drive_through(
        lambda start: FaultyPolicy(start + HEALTHY_S, delay_s=0.35, every_call=True), duration_s=HEALTHY_S + 1.6
    )
    assert time_to_zero(applied, policy.fault_began_s) <= PERIOD_S + 0.05
    assert not any((left, right) == late_wheels for _, left, right in applied)
    assert {t.fault for t in ticks if t.time_s > policy.fault_began_s} == {"slow_policy"}


def test_frames_that_stop_arriving_stop_the_base_within_a_period_of_the_frame_timeout():
    policy, ticks, applied, last_frame_s, _ = drive_through(
        lambda start: FaultyPolicy(math.inf), duration_s=HEALTHY_S + 1.2, camera_stops_after_s=HEALTHY_S
    )
    assert time_to_zero(applied, last_frame_s + FRAME_TIMEOUT_S) <= PERIOD_S + 0.05
    assert ticks[-1].fault == "stale_frames"


@pytest.mark.parametrize("bad_output", [math.nan, math.inf])
def test_a_non_finite_output_stops_the_base_in_the_same_period(bad_output):
    policy, ticks, applied, _, _ = drive_through(
        lambda start: FaultyPolicy(start + HEALTHY_S, output_radps=bad_output, every_call=True),
        duration_s=HEALTHY_S + 0.6,
    )
    assert time_to_zero(applied, policy.fault_began_s) <= 0.05
    assert {t.fault for t in ticks if t.time_s > policy.fault_began_s} == {"bad_output"}
