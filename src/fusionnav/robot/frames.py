"""Frame sources: where the control loop gets its newest synchronized color + depth pair.

Every source (RealSense camera, ROS subscriber, episode replay) has the same one-method face,
`latest() -> Frame | None`: the newest pair it holds, never a queue. Times are on the host's
`time.monotonic()` clock, in seconds, so the watchdog can compare them with its own.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from fusionnav.errors import UserError


class FrameSourceError(UserError):
    """A frame source has failed for good (camera unplugged, stream closed); the loop must stop."""


@dataclass(frozen=True)
class Frame:
    """One synchronized pair at the sensor boundary."""

    color: np.ndarray  # (H, W, 3) uint8 RGB
    depth: np.ndarray  # (H, W) uint16, aligned to color
    depth_scale_m: float  # metres per depth unit
    timestamp_s: float  # capture time on time.monotonic()'s clock
    sequence: int  # increases by at least one per new pair


class FrameSource(Protocol):
    def latest(self) -> Frame | None:
        """The newest pair, or None before the first; raises FrameSourceError once the source is dead."""

    def close(self) -> None: ...


class LatestFrame:
    """A one-slot, thread-safe mailbox: producers `put`, the loop takes the newest with `latest`.

    An older pair is overwritten, never queued, so the loop always acts on what the camera sees now.
    """

    def __init__(self):
        self._lock = threading.Lock()
        self._frame: Frame | None = None
        self._error: FrameSourceError | None = None
        self._sequence = 0

    def put(self, color: np.ndarray, depth: np.ndarray, depth_scale_m: float, timestamp_s: float) -> None:
        with self._lock:
            self._sequence += 1
            self._frame = Frame(color, depth, depth_scale_m, timestamp_s, self._sequence)

    def fail(self, message: str) -> None:
        """Mark the source dead; the next `latest()` raises FrameSourceError(message)."""
        with self._lock:
            self._error = FrameSourceError(message)

    def latest(self) -> Frame | None:
        with self._lock:
            if self._error is not None:
                raise self._error
            return self._frame

    def close(self) -> None:
        pass


class ReplayFrameSource:
    """Plays recorded episodes back in real time through the camera's interface.

    Frame i of the recording becomes available at its recorded time offset (divided by `speed`)
    after the first `latest()` call; episodes follow one another, one frame period apart.
    `finished` turns true once the last frame has been handed out.
    """

    def __init__(
        self,
        dataset_root: str | Path,
        episode: str | None = None,
        speed: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ):
        from fusionnav.data.episodes import list_episodes

        if speed <= 0:
            raise UserError(f"replay speed must be positive, got {speed}")
        episodes = list_episodes(dataset_root)
        if episode is not None:
            episodes = [e for e in episodes if e.name == episode]
            if not episodes:
                raise UserError(f"dataset {dataset_root} has no episode named {episode!r}")
        self._frames: list[tuple[object, int]] = []
        offsets: list[np.ndarray] = []
        start = 0.0
        for ep in episodes:
            relative = np.maximum.accumulate(ep.timestamps_s - ep.timestamps_s[0])
            offsets.append(start + relative)
            self._frames += [(ep, i) for i in range(len(ep))]
            step = float(np.median(np.diff(relative))) if len(ep) > 1 else 0.2
            start += float(relative[-1]) + step
        self._offsets_s = np.concatenate(offsets) / speed
        self._clock = clock
        self._start_s: float | None = None
        self._last_index = -1

    def __len__(self) -> int:
        return len(self._frames)

    def latest(self) -> Frame | None:
        now = self._clock()
        if self._start_s is None:
            self._start_s = now
        index = int(np.searchsorted(self._offsets_s, now - self._start_s, side="right")) - 1
        if index < 0:
            return None
        self._last_index = max(self._last_index, index)
        episode, i = self._frames[index]
        # Copies, as a camera hands over fresh buffers; the episode's memory map stays read-only.
        return Frame(
            np.array(episode.color[i]),
            np.array(episode.depth[i]),
            episode.meta.depth_scale_m,
            self._start_s + float(self._offsets_s[index]),
            index + 1,
        )

    @property
    def finished(self) -> bool:
        return self._last_index == len(self._frames) - 1

    def close(self) -> None:
        pass
