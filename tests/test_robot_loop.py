"""The control loop and its watchdog, driven period by period with injected faults."""

import logging
import math
import threading
import time

import numpy as np
import pytest

from fusionnav.robot.base import STOP, BaseLostError
from fusionnav.robot.frames import FrameSourceError, LatestFrame
from fusionnav.robot.kinematics import DiffDrive
from fusionnav.robot.loop import ControlLoop, LoopConfig

COLOR = np.zeros((9, 16, 3), np.uint8)
DEPTH = np.zeros((9, 16), np.uint16)


class FakeClock:
    def __init__(self):
        self.now_s = 100.0

    def __call__(self):
        return self.now_s


class ScriptedPolicy:
    """Returns `output_radps` and remembers which frames it was shown (by their color's first pixel)."""

    def __init__(self, output_radps=0.3):
        self.output_radps = output_radps
        self.seen = []
        self.error = None

    def __call__(self, color, depth, depth_scale_m):
        if self.error:
            raise self.error
        self.seen.append(int(color[0, 0, 0]))
        return self.output_radps


class RecordingBase:
    def __init__(self):
        self.sent = []
        self.acknowledging = True
        self.lost = False

    def send(self, command):
        if self.lost:
            raise BaseLostError("serial port /dev/null is gone")
        self.sent.append(command)
        return self.acknowledging

    def close(self):
        pass


def frame_with_mark(mark):
    color = COLOR.copy()
    color[0, 0, 0] = mark
    return color


def make_loop(**config):
    clock = FakeClock()
    source, policy, base = LatestFrame(), ScriptedPolicy(), RecordingBase()
    loop = ControlLoop(source, policy, base, DiffDrive(0.035, 0.115), LoopConfig(**config), clock=clock)
    return loop, clock, source, policy, base


def test_loop_sends_policy_command_as_eq9_wheel_velocities():
    loop, clock, source, policy, base = make_loop()
    source.put(COLOR, DEPTH, 0.001, clock.now_s)
    tick = loop.step()
    command = base.sent[-1]
    assert tick.fault is None and tick.acknowledged
    assert command.linear_velocity_mps == 0.1 and command.angular_velocity_radps == pytest.approx(0.3)
    assert command.right_wheel_radps == pytest.approx((0.1 + 0.3 * 0.115) / 0.035)
    assert command.left_wheel_radps == pytest.approx((0.1 - 0.3 * 0.115) / 0.035)


def test_loop_clamps_angular_velocity_to_the_configured_bound():
    loop, clock, source, policy, base = make_loop(max_angular_velocity_radps=0.5)
    policy.output_radps = -4.0
    source.put(COLOR, DEPTH, 0.001, clock.now_s)
    tick = loop.step()
    assert base.sent[-1].angular_velocity_radps == -0.5
    assert tick.policy_output_radps == -4.0


def test_loop_acts_on_the_newest_pair_and_drops_older_ones():
    loop, clock, source, policy, base = make_loop()
    for mark in (1, 2, 3):
        source.put(frame_with_mark(mark), DEPTH, 0.001, clock.now_s)
    loop.step()
    clock.now_s += 0.2
    loop.step()  # no new pair: the last command is repeated, the policy is not rerun
    source.put(frame_with_mark(4), DEPTH, 0.001, clock.now_s)
    loop.step()
    assert policy.seen == [3, 4]
    assert len(base.sent) == 3 and not any(c.is_stop for c in base.sent)


def test_base_stays_stopped_until_the_first_frames_arrive():
    loop, clock, source, policy, base = make_loop()
    tick = loop.step()
    assert tick.fault == "no_frames" and base.sent == [STOP] and policy.seen == []


def test_watchdog_stops_base_when_frames_go_stale_and_resumes_when_they_return(caplog):
    loop, clock, source, policy, base = make_loop(frame_timeout_s=0.5)
    source.put(COLOR, DEPTH, 0.001, clock.now_s)
    assert loop.step().fault is None
    with caplog.at_level(logging.INFO, logger="fusionnav.robot"):
        clock.now_s += 0.4
        assert loop.step().fault is None  # 0.4 s old: still fresh
        clock.now_s += 0.2  # 0.6 s old: the very next period sends zero
        tick = loop.step()
        assert tick.fault == "stale_frames" and base.sent[-1] == STOP
        clock.now_s += 0.2
        assert loop.step().fault == "stale_frames" and base.sent[-1] == STOP
        source.put(COLOR, DEPTH, 0.001, clock.now_s)
        tick = loop.step()
    assert tick.fault is None and not base.sent[-1].is_stop
    stops = [r for r in caplog.records if "base stopped" in r.getMessage()]
    assert len(stops) == 1 and "0.60 s old" in stops[0].getMessage()
    assert loop.watchdog.stops == 1


@pytest.mark.parametrize("bad_output", [math.nan, math.inf, -math.inf])
def test_watchdog_stops_base_when_policy_output_is_not_finite(bad_output):
    loop, clock, source, policy, base = make_loop()
    source.put(COLOR, DEPTH, 0.001, clock.now_s)
    loop.step()
    policy.output_radps = bad_output
    clock.now_s += 0.2
    source.put(COLOR, DEPTH, 0.001, clock.now_s)
    tick = loop.step()
    assert tick.fault == "bad_output" and base.sent[-1] == STOP
    policy.output_radps = 0.1
    clock.now_s += 0.2
    source.put(COLOR, DEPTH, 0.001, clock.now_s)
    tick = loop.step()
    assert tick.fault is None and base.sent[-1].angular_velocity_radps == pytest.approx(0.1)


def simulated_time_loop(thinking_s):
    """A loop with an injected clock and sleep, as the simulator's: the policy runs inline, and
    takes `thinking_s` seconds on that clock."""
    clock = FakeClock()
    source, base = LatestFrame(), RecordingBase()

    def policy(color, depth, depth_scale_m):
        clock.now_s += thinking_s
        return 0.3

    def sleep(seconds):
        clock.now_s += seconds

    loop = ControlLoop(source, policy, base, DiffDrive(0.035, 0.115), LoopConfig(), clock=clock, sleep=sleep)
    return loop, clock, source, base


def test_a_policy_slower_than_the_period_on_the_injected_clock_stops_the_base():
    loop, clock, source, base = simulated_time_loop(thinking_s=0.35)
    source.put(COLOR, DEPTH, 0.001, clock.now_s)
    tick = loop.step()
    assert tick.fault == "slow_policy" and tick.policy_output_radps is None and base.sent == [STOP]
    clock.now_s += 0.05
    assert loop.step().fault == "slow_policy" and base.sent[-1] == STOP  # no new frame: still stopped


def test_a_command_from_a_frame_that_went_stale_during_inference_is_never_sent():
    loop, clock, source, base = simulated_time_loop(thinking_s=0.1)
    source.put(COLOR, DEPTH, 0.001, clock.now_s - 0.45)  # fresh when the period starts, 0.55 s old after the policy
    tick = loop.step()
    assert tick.fault == "stale_frames" and base.sent == [STOP]


@pytest.mark.parametrize("frame_timeout_s", [0.0, -0.5, math.nan, math.inf])
def test_frame_timeout_must_be_finite_and_positive(frame_timeout_s):
    with pytest.raises(ValueError, match="frame timeout must be a finite number of seconds above 0"):
        LoopConfig(frame_timeout_s=frame_timeout_s)


def test_watchdog_stops_base_when_it_stops_acknowledging_and_drives_again_once_it_answers():
    loop, clock, source, policy, base = make_loop()
    source.put(COLOR, DEPTH, 0.001, clock.now_s)
    loop.step()
    base.acknowledging = False
    clock.now_s += 0.2
    source.put(COLOR, DEPTH, 0.001, clock.now_s)
    tick = loop.step()
    assert tick.fault == "base_silent" and not tick.acknowledged
    unheard, follow_up = base.sent[-2:]
    assert not unheard.is_stop and follow_up == STOP  # zero follows in the same period
    base.acknowledging = True
    clock.now_s += 0.2
    source.put(COLOR, DEPTH, 0.001, clock.now_s)
    tick = loop.step()
    assert base.sent[-1] == STOP and tick.fault is None  # first a stop must be heard...
    clock.now_s += 0.2
    source.put(COLOR, DEPTH, 0.001, clock.now_s)
    loop.step()
    assert not base.sent[-1].is_stop  # ...then it drives


def test_a_dead_frame_source_ends_the_run_with_a_stopped_base():
    loop, clock, source, policy, base = make_loop(rate_hz=50)
    loop.clock = time.monotonic
    source.put(COLOR, DEPTH, 0.001, time.monotonic())
    threading.Timer(0.1, source.fail, ["the RealSense camera stopped delivering frames"]).start()
    with pytest.raises(FrameSourceError, match="stopped delivering"):
        loop.run(duration_s=5.0)
    assert not base.sent[0].is_stop and base.sent[-1] == STOP


def test_a_policy_error_ends_the_run_with_a_stopped_base():
    loop, clock, source, policy, base = make_loop()
    source.put(COLOR, DEPTH, 0.001, clock.now_s)
    policy.error = RuntimeError("model exploded")
    with pytest.raises(RuntimeError, match="model exploded"):
        loop.run(duration_s=1.0)
    assert base.sent == [STOP]


def test_a_lost_base_ends_the_run_at_once():
    loop, clock, source, policy, base = make_loop(rate_hz=50)
    loop.clock = time.monotonic
    source.put(COLOR, DEPTH, 0.001, time.monotonic())
    base.lost = True
    started = time.monotonic()
    with pytest.raises(BaseLostError, match="is gone"):
        loop.run(duration_s=5.0)
    assert time.monotonic() - started < 1.0


def test_run_keeps_its_rate_and_records_frame_to_command_latency():
    loop, clock, source, policy, base = make_loop(rate_hz=20)
    loop.clock = time.monotonic
    stop = threading.Event()

    def camera():
        while not stop.wait(0.01):
            source.put(COLOR, DEPTH, 0.001, time.monotonic())

    producer = threading.Thread(target=camera)
    producer.start()
    try:
        stats = loop.run(duration_s=0.5)
    finally:
        stop.set()
        producer.join()
    summary = stats.summary()
    assert 9 <= summary["ticks"] <= 11
    assert summary["commands_from_policy"] >= 8
    assert 0 <= summary["latency_p50_ms"] < 50
    assert base.sent[-1] == STOP
    assert "missed 50 ms deadlines" in stats.format()


def test_stop_event_ends_the_run_with_a_stopped_base():
    loop, clock, source, policy, base = make_loop(rate_hz=50)
    loop.clock = time.monotonic
    stop = threading.Event()
    threading.Timer(0.1, stop.set).start()
    started = time.monotonic()
    loop.run(stop=stop)
    assert time.monotonic() - started < 1.0 and base.sent[-1] == STOP
