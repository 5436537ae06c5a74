"""The pairing rule shared by the live recorder and the bag importer.

A frame is a color image and a depth image whose header stamps are within `slop_s` of each
other (live, ROS 1 and ROS 2 alike: `StampPairer`, the nearest partner as each image arrives;
bags: `match_color_depth`, mutual nearest stamps). Its label is the most recent velocity command received at or before the frame
was complete, and only if that command is no older than `max_command_age_s`; a frame without
such a command is dropped and counted (the operator was not steering, or teleop stalled).

Times here are receive times in seconds on one clock: ROS time at the recorder's callbacks,
or the bag's record timestamps (which `rosbag record` takes the same way).
"""

from __future__ import annotations

import bisect
import threading
from collections import deque
from dataclasses import dataclass, fields

import numpy as np

DEFAULT_MAX_COMMAND_AGE_S = 0.5
DEFAULT_SLOP_S = 0.02


@dataclass(frozen=True)
class Command:
    """One velocity command: angular velocity about z (rad/s) and forward velocity (m/s)."""

    time_s: float
    angular_velocity_radps: float
    linear_velocity_mps: float


def header_stamp_s(msg) -> float:
    """A message's header stamp in seconds: ROS 1 (`secs`, `nsecs`) or ROS 2 and rosbags (`sec`, `nanosec`)."""
    stamp = msg.header.stamp
    if hasattr(stamp, "nanosec"):
        return stamp.sec + stamp.nanosec * 1e-9
    return stamp.secs + stamp.nsecs * 1e-9


def twist_to_command(msg, time_s: float) -> Command:
    """A Command from geometry_msgs/Twist or TwistStamped (rospy or rosbags message)."""
    twist = msg.twist if hasattr(msg, "twist") else msg
    return Command(time_s, float(twist.angular.z), float(twist.linear.x))


class CommandHistory:
    """Commands in time order; `label_for(t)` answers with the rule above."""

    def __init__(self, max_command_age_s: float = DEFAULT_MAX_COMMAND_AGE_S):
        self.max_command_age_s = max_command_age_s
        self._times: list[float] = []
        self._commands: list[Command] = []

    def __len__(self) -> int:
        return len(self._commands)

    def add(self, command: Command) -> None:
        at = bisect.bisect_right(self._times, command.time_s)
        self._times.insert(at, command.time_s)
        self._commands.insert(at, command)

    def label_for(self, frame_time_s: float) -> Command | None:
        """The most recent command at or before `frame_time_s`, or None if none is fresh enough."""
        at = bisect.bisect_right(self._times, frame_time_s)
        if at == 0:
            return None
        command = self._commands[at - 1]
        return command if frame_time_s - command.time_s <= self.max_command_age_s else None

    def forget_before(self, time_s: float) -> None:
        """Drop commands that can no longer label a frame at or after `time_s` (bounds a live history)."""
        keep_from = bisect.bisect_left(self._times, time_s - self.max_command_age_s)
        del self._times[:keep_from], self._commands[:keep_from]


class StampPairer:
    """Live color + depth pairing by header stamp, for any middleware's subscription callbacks.

    Each arriving image is paired with the other role's held image of the nearest stamp if the
    two are within `slop_s`; a pair uses both images once and drops every held image older than
    them. Each role holds at most `queue_size` unpaired images (the oldest go first).
    """

    def __init__(self, slop_s: float = DEFAULT_SLOP_S, queue_size: int = 10):
        self.slop_s = slop_s
        self._held = {"color": deque(maxlen=queue_size), "depth": deque(maxlen=queue_size)}  # (stamp_s, msg)
        self._lock = threading.Lock()

    def add(self, role: str, msg, stamp_s: float) -> tuple[object, object] | None:
        """Hold `msg` (role 'color' or 'depth'); return (color msg, depth msg) when it completes a pair."""
        other = "depth" if role == "color" else "color"
        with self._lock:
            candidates = self._held[other]
            nearest = min(candidates, key=lambda held: abs(held[0] - stamp_s), default=None)
            if nearest is None or abs(nearest[0] - stamp_s) > self.slop_s:
                self._held[role].append((stamp_s, msg))
                return None
            oldest_kept = max(nearest[0], stamp_s)
            for held in self._held.values():
                while held and held[0][0] <= oldest_kept:
                    held.popleft()
            return (msg, nearest[1]) if role == "color" else (nearest[1], msg)


def match_color_depth(
    color_stamps_s: np.ndarray, depth_stamps_s: np.ndarray, slop_s: float = DEFAULT_SLOP_S
) -> list[tuple[int, int]]:
    """Pair color and depth images whose stamps are each other's nearest and within `slop_s`.

    Returns (color index, depth index) pairs in color-stamp order; every image is used at most once.
    """
    color = np.asarray(color_stamps_s, dtype=np.float64)
    depth = np.asarray(depth_stamps_s, dtype=np.float64)
    if color.size == 0 or depth.size == 0:
        return []
    nearest_depth = _nearest(depth, color)
    nearest_color = _nearest(color, depth)
    pairs = []
    for ci in np.argsort(color, kind="stable"):
        di = nearest_depth[ci]
        if nearest_color[di] == ci and abs(color[ci] - depth[di]) <= slop_s:
            pairs.append((int(ci), int(di)))
    return pairs


def _nearest(candidates: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """For each query, the index into `candidates` of the closest value."""
    order = np.argsort(candidates, kind="stable")
    ranked = candidates[order]
    right = np.clip(np.searchsorted(ranked, queries), 0, len(ranked) - 1)
    left = np.clip(right - 1, 0, len(ranked) - 1)
    take_left = np.abs(queries - ranked[left]) <= np.abs(ranked[right] - queries)
    return order[np.where(take_left, left, right)]


def nearest_offset_s(a_stamps_s: np.ndarray, b_stamps_s: np.ndarray) -> float | None:
    """Median distance from each stamp in `a` to the nearest in `b` (to suggest a --slop)."""
    a = np.asarray(a_stamps_s, dtype=np.float64)
    b = np.asarray(b_stamps_s, dtype=np.float64)
    if a.size == 0 or b.size == 0:
        return None
    return float(np.median(np.abs(a - b[_nearest(b, a)])))


@dataclass
class FrameCounts:
    """What happened to the messages of one episode or bag."""

    color: int = 0  # color images received
    depth: int = 0  # depth images received
    commands: int = 0  # velocity commands received
    pairs: int = 0  # synchronized color+depth pairs
    written: int = 0  # frames written to the episode
    stale_command: int = 0  # pairs dropped: no command within max age
    unreadable: int = 0  # messages or pairs dropped: could not be decoded
    size_mismatch: int = 0  # pairs dropped: depth not the color's size, or size changed mid-episode

    @property
    def dropped(self) -> int:
        return self.stale_command + self.unreadable + self.size_mismatch

    def merge(self, other: FrameCounts) -> None:
        for spec in fields(self):
            setattr(self, spec.name, getattr(self, spec.name) + getattr(other, spec.name))

    def describe(self, max_command_age_s: float, outcome: str = "written") -> str:
        """One line for people: how many frames were written (or will be) and why any were dropped."""
        line = f"{self.written} frames {outcome} from {self.pairs} color+depth pairs"
        reasons = []
        if self.stale_command:
            reasons.append(f"{self.stale_command} without a command in the last {max_command_age_s:g} s")
        if self.unreadable:
            reasons.append(f"{self.unreadable} unreadable")
        if self.size_mismatch:
            reasons.append(f"{self.size_mismatch} with mismatched image sizes")
        line += f"; dropped {self.dropped} ({', '.join(reasons)})" if reasons else "; none dropped"
        unpaired_color, unpaired_depth = self.color - self.pairs, self.depth - self.pairs
        if unpaired_color > 0 or unpaired_depth > 0:
            line += f"; {max(unpaired_color, 0)} color and {max(unpaired_depth, 0)} depth images had no partner"
        return line
