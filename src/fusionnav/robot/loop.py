"""The control loop: frame source -> policy -> clamp -> kinematics -> base, at a fixed rate.

Each part has one job; they are wired here, once. The ROS node and `fusionnav drive` build the
same loop and differ only in the source and base they pass in.

Every period the loop takes the newest synchronized pair (older ones were overwritten, never
queued), asks the watchdog whether it may drive, runs the policy on a new pair with the period's
end as its deadline, asks the watchdog again (answer in time, finite, frame still fresh), clamps
the angular velocity, turns the twist into wheel velocities (Eq. 9) and sends them. Whatever ends
the run (duration over, replay finished, Ctrl-C, a dead camera or serial port, a policy error),
the last thing the loop does is command zero velocity.

In real time the policy runs in a worker thread (`fusionnav.robot.inference`): a policy that hangs
or is slower than the period cannot hold the loop, which sends zero at the deadline and every
period after until the policy answers in time again.

The simulator runs this same loop (`fusionnav.sim.parts`): a simulated camera and base, and a
clock whose `sleep` runs the simulation instead of waiting, so a trial is faster than real time
and the same seed drives the same run. With such a clock the policy runs in the loop's thread and
its time is read on that clock.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fusionnav.errors import UserError
from fusionnav.robot.base import STOP, Base, BaseLostError, DriveCommand
from fusionnav.robot.frames import FrameSource
from fusionnav.robot.inference import InlineInference, Policy, ThreadedInference
from fusionnav.robot.kinematics import DiffDrive
from fusionnav.robot.spec import PAPER_ROBOT
from fusionnav.robot.watchdog import BASE_SILENT, Watchdog

log = logging.getLogger("fusionnav.robot")


@dataclass
class LoopConfig:
    rate_hz: float = PAPER_ROBOT.control_hz
    linear_velocity_mps: float = PAPER_ROBOT.linear_velocity_mps  # fixed, as in the paper
    max_angular_velocity_radps: float = PAPER_ROBOT.max_angular_velocity_radps  # the output is clamped to +-this
    frame_timeout_s: float = PAPER_ROBOT.frame_timeout_s  # older frames stop the base

    def __post_init__(self):
        if not self.rate_hz > 0:
            raise ValueError(f"control rate must be positive, got {self.rate_hz} Hz")
        if not self.max_angular_velocity_radps >= 0:
            raise ValueError(f"angular velocity bound must be >= 0, got {self.max_angular_velocity_radps} rad/s")
        if not 0 < self.frame_timeout_s < math.inf:
            raise ValueError(
                f"frame timeout must be a finite number of seconds above 0, got {self.frame_timeout_s}; "
                f"pass e.g. --frame-timeout {PAPER_ROBOT.frame_timeout_s:g}"
            )

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


def loop_parts_from(settings) -> tuple[LoopConfig, DiffDrive]:
    """(LoopConfig, DiffDrive) from the options `drive` and `ros node` share (`rate`, `linear_velocity`,
    `max_angular_velocity`, `frame_timeout`, `wheel_radius`, `half_track`: parsed flags or node settings)."""
    try:
        config = LoopConfig(
            rate_hz=settings.rate,
            linear_velocity_mps=settings.linear_velocity,
            max_angular_velocity_radps=settings.max_angular_velocity,
            frame_timeout_s=settings.frame_timeout,
        )
    except ValueError as err:
        raise UserError(str(err)) from None
    return config, DiffDrive(settings.wheel_radius, settings.half_track)


@dataclass
class Tick:
    """What one control period did."""

    time_s: float  # when it started (time.monotonic())
    command: DriveCommand
    acknowledged: bool
    fault: str | None  # the watchdog's verdict; None when the policy's command went out
    policy_output_radps: float | None  # the policy's raw output on a new pair, else None
    latency_s: float | None  # frame capture -> command sent, for a command from a new pair


@dataclass
class LoopStats:
    """Latency from frame capture to command sent, and missed control deadlines."""

    period_s: float
    latencies_s: list[float] = field(default_factory=list)
    ticks: int = 0
    stopped_ticks: int = 0
    missed_deadlines: int = 0

    def record(self, tick: Tick, sent_s: float) -> None:
        self.ticks += 1
        self.stopped_ticks += tick.fault is not None
        self.missed_deadlines += sent_s - tick.time_s > self.period_s
        if tick.latency_s is not None:
            self.latencies_s.append(tick.latency_s)

    def summary(self) -> dict:
        latencies_ms = np.asarray(self.latencies_s) * 1e3
        return {
            "ticks": self.ticks,
            "stopped_ticks": self.stopped_ticks,
            "commands_from_policy": len(latencies_ms),
            "latency_p50_ms": float(np.percentile(latencies_ms, 50)) if len(latencies_ms) else math.nan,
            "latency_p99_ms": float(np.percentile(latencies_ms, 99)) if len(latencies_ms) else math.nan,
            "missed_deadlines": self.missed_deadlines,
            "deadline_ms": self.period_s * 1e3,
        }

    def format(self) -> str:
        s = self.summary()
        return (
            f"{s['ticks']} periods, {s['commands_from_policy']} policy commands, {s['stopped_ticks']} stopped by "
            f"the watchdog; frame->command latency p50 {s['latency_p50_ms']:.1f} ms, p99 "
            f"{s['latency_p99_ms']:.1f} ms; {s['missed_deadlines']} missed {s['deadline_ms']:.0f} ms deadlines"
        )


class ControlLoop:
    """The loop over its parts. `clock()` gives the time in seconds; `sleep(seconds)`, when given,
    waits for the next period instead of waiting on `run`'s stop event (the simulator's clock runs
    the simulation there), and the policy then runs in the loop's thread, timed on `clock`; without
    it the policy runs in a worker thread the loop waits on only until the deadline. `logger`
    takes the watchdog's lines."""

    def __init__(
        self,
        source: FrameSource,
        policy: Policy,
        base: Base,
        drive: DiffDrive | None = None,
        config: LoopConfig | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] | None = None,
        logger: logging.Logger = log,
    ):
        self.source = source
        self.policy = policy
        self.base = base
        self.drive = drive or DiffDrive()
        self.config = config or LoopConfig()
        self.clock = clock
        self.sleep = sleep
        self.log = logger
        self.watchdog = Watchdog(self.config.frame_timeout_s, logger)
        self.inference = ThreadedInference() if sleep is None else InlineInference(clock)
        self.stats = LoopStats(self.config.period_s)
        self._last_sequence: int | None = None  # of the last frame the policy was given
        self._policy_output = math.nan  # its answer, repeated until a new frame comes
        self._policy_fault: tuple[str, str] | None = None  # the watchdog's verdict on that answer

    def command_for(self, angular_velocity_radps: float) -> DriveCommand:
        """Clamp the angular velocity and add the wheel velocities that realize the twist (Eq. 9)."""
        bound = self.config.max_angular_velocity_radps
        angular = min(bound, max(-bound, angular_velocity_radps))
        linear = self.config.linear_velocity_mps
        right, left = self.drive.wheel_velocities(linear, angular)
        return DriveCommand(linear, angular, left, right)

    def step(self, scheduled_s: float | None = None) -> Tick:
        """One control period. Raises FrameSourceError / BaseLostError when a part is gone for good."""
        now = self.clock()
        start = now if scheduled_s is None else scheduled_s
        frame = self.source.latest()
        fault = self.watchdog.check_frame(frame, now)
        new_output = None
        if fault is None:
            if frame.sequence != self._last_sequence:
                self._last_sequence = frame.sequence
                budget_s = start + self.config.period_s - now
                new_output = self.inference.infer(self.policy, frame, budget_s)
                self._policy_output = math.nan if new_output is None else new_output
                self._policy_fault = self.watchdog.check_output(new_output, budget_s)
            fault = self._policy_fault or self.watchdog.check_frame(frame, self.clock())
        probing = fault is None and self.watchdog.fault == BASE_SILENT  # drive again only once a stop is heard
        command = STOP if fault or probing else self.command_for(self._policy_output)
        acknowledged = self.base.send(command)
        sent = self.clock()
        if not acknowledged:
            fault = (BASE_SILENT, "the base did not acknowledge a command")
            if not command.is_stop:
                self.base.send(STOP)
        self.watchdog.update(fault)
        latency = sent - frame.timestamp_s if new_output is not None and fault is None and not probing else None
        tick = Tick(
            start, command if acknowledged else STOP, acknowledged, fault[0] if fault else None, new_output, latency
        )
        self.stats.record(tick, sent)
        return tick

    def run(
        self,
        duration_s: float | None = None,
        stop: threading.Event | None = None,
        on_tick: Callable[[Tick], None] | None = None,
    ) -> LoopStats:
        """Run at the configured rate until `duration_s` passes, `stop` is set or the source finishes.

        A period that overruns is not made up by bursting: the next one starts at once and the
        schedule moves on from there (the overrun counts as a missed deadline).
        """
        stop = stop or threading.Event()
        period = self.config.period_s
        scheduled = self.clock()
        end = None if duration_s is None else scheduled + duration_s
        try:
            while not stop.is_set() and (end is None or scheduled < end):
                tick = self.step(scheduled)
                if on_tick is not None:
                    on_tick(tick)
                if getattr(self.source, "finished", False):
                    break
                scheduled += period
                wait = scheduled - self.clock()
                if wait > 0:
                    if self.sleep is None:
                        stop.wait(wait)
                    else:
                        self.sleep(wait)
                else:
                    scheduled = self.clock()
        finally:
            self.stop_base()
            self.inference.close()
        return self.stats

    def stop_base(self) -> None:
        """Command zero velocity; a base that is already gone is left to its own timeout."""
        try:
            if not self.base.send(STOP):
                self.log.warning("the base did not acknowledge the final stop command")
        except BaseLostError:
            pass
