"""The watchdog: decides, every control period, whether the base may move.

It stops the base (the loop sends zero velocity that same period) when the newest frame pair is
older than `frame_timeout_s` (checked when the period starts and again when the policy has
answered), when the policy did not answer within the period, when its output is not a finite
number, or when the base stopped acknowledging commands; it lets the base move again as soon as
the cause clears. It logs one line when it stops the base and one when it resumes, not one per
period. The loop's thread makes every check: the policy runs apart from it
(`fusionnav.robot.inference`), so it cannot hold them up.
"""

from __future__ import annotations

import logging
import math

from fusionnav.robot.frames import Frame

log = logging.getLogger("fusionnav.robot")

NO_FRAMES = "no_frames"
STALE_FRAMES = "stale_frames"
BAD_OUTPUT = "bad_output"
SLOW_POLICY = "slow_policy"
BASE_SILENT = "base_silent"


class Watchdog:
    def __init__(self, frame_timeout_s: float = 0.5, logger: logging.Logger = log):
        self.frame_timeout_s = frame_timeout_s
        self.log = logger
        self.fault: str | None = NO_FRAMES  # the kind of fault in force, None while the base may move
        self.stops = 0  # how many times the watchdog stopped a moving base

    def check_frame(self, frame: Frame | None, now_s: float) -> tuple[str, str] | None:
        """(kind, message) if this frame must not drive the base, else None."""
        if frame is None:
            return NO_FRAMES, "no frames have arrived yet"
        age_s = now_s - frame.timestamp_s
        if age_s > self.frame_timeout_s:
            return STALE_FRAMES, f"the newest frames are {age_s:.2f} s old (timeout {self.frame_timeout_s:g} s)"
        return None

    @staticmethod
    def check_output(angular_velocity_radps: float | None, budget_s: float) -> tuple[str, str] | None:
        """The verdict on the policy's answer: None when it did not come within `budget_s` seconds."""
        if angular_velocity_radps is None:
            return SLOW_POLICY, f"the policy did not answer within its {budget_s * 1e3:.0f} ms deadline"
        if not math.isfinite(angular_velocity_radps):
            return BAD_OUTPUT, f"the policy returned {angular_velocity_radps} rad/s"
        return None

    def update(self, fault: tuple[str, str] | None) -> None:
        """Record this period's verdict and log a line on each change between moving and stopped."""
        kind = fault[0] if fault else None
        if kind == self.fault:
            return
        if kind is None:
            self.log.info("watchdog: driving (frames fresh, output finite, base answering)")
        else:
            self.stops += self.fault is None
            self.log.warning("watchdog: base stopped, %s", fault[1])
        self.fault = kind
