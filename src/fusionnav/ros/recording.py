"""The teleoperation recorder's episode logic, shared by the ROS 1 (`ros.recorder`) and ROS 2
(`ros.ros2_recorder`) nodes, which only wire it to their middleware.

Each color + depth pair (`fusionnav.ros.pairing.StampPairer`) is labelled by the pairing rule of
`fusionnav.ros.pairing` and appended to the current episode at once: every frame is flushed
when written (and fsynced every few frames), so a recorder that is killed keeps every frame it
had written. `EpisodeRecorder` knows nothing of rospy or rclpy; every method is thread-safe.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from tqdm import tqdm

from fusionnav.data.episodes import CameraIntrinsics, EpisodeMeta, EpisodeWriter, init_dataset
from fusionnav.ros.images import (
    ImageError,
    camera_info_to_intrinsics,
    color_to_rgb,
    depth_to_millimetres,
    is_compressed,
)
from fusionnav.ros.pairing import (
    DEFAULT_MAX_COMMAND_AGE_S,
    DEFAULT_SLOP_S,
    Command,
    CommandHistory,
    FrameCounts,
    StampPairer,
    header_stamp_s,
)
from fusionnav.ros.topics import CameraTopics


@dataclass
class RecorderConfig:
    """Everything `fusionnav ros record` and `fusionnav ros2 record` can be told."""

    out: Path
    topics: CameraTopics = field(default_factory=CameraTopics)
    max_command_age_s: float = DEFAULT_MAX_COMMAND_AGE_S
    slop_s: float = DEFAULT_SLOP_S
    queue_size: int = 10  # per-topic synchronizer queue (pairs are lost when it is too short)
    environment: str = ""
    family: str = "real"
    start_idle: bool = False  # wait for ~start instead of recording at once
    node_name: str = "fusionnav_recorder"
    fsync_every: int = 30  # frames between fsyncs: bounds what a power cut can take
    silence_warning_s: float = 5.0  # warn when a topic sends nothing for this long while recording
    ros_arguments: tuple[str, ...] = ()  # ROS 1: __name:=NAME, /topic:=/other; ROS 2: --ros-args -r ... -p ...
    source: str = "ros"  # stored with each episode: "ros" (ROS 1) or "ros2"


@dataclass
class EpisodeSummary:
    name: str
    counts: FrameCounts
    duration_s: float
    written: bool  # False when no frame was recorded (then no episode directory exists)


class EpisodeRecorder:
    """The current episode and its counts; every method is safe to call from any ROS thread."""

    def __init__(self, config: RecorderConfig, say=tqdm.write):
        self.config = config
        self.root = init_dataset(config.out)
        self._say = say
        self._lock = threading.RLock()
        self._history = CommandHistory(config.max_command_age_s)
        self._intrinsics: CameraIntrinsics | None = None
        self._writer: EpisodeWriter | None = None
        self._name: str | None = None
        self._counts = FrameCounts()
        self._started_at = 0.0
        self._warned: set[str] = set()
        self.summaries: list[EpisodeSummary] = []

    @property
    def recording(self) -> bool:
        return self._name is not None

    @property
    def episode_name(self) -> str | None:
        return self._name

    @property
    def has_intrinsics(self) -> bool:
        return self._intrinsics is not None

    def counts(self) -> FrameCounts:
        with self._lock:
            return replace(self._counts)

    def start(self) -> str:
        """Begin a new episode (its directory appears with its first frame); return its name."""
        with self._lock:
            if self._name is not None:
                return self._name
            self._name = self._new_name()
            self._counts = FrameCounts()
            self._started_at = time.monotonic()
            self._warned.clear()
            self._say(f"episode {self._name}: recording into {self.root}")
            return self._name

    def stop(self) -> EpisodeSummary | None:
        """End the current episode, close its files and report it; None if none was recording."""
        with self._lock:
            if self._name is None:
                return None
            if self._writer is not None:
                self._writer.close()
            summary = EpisodeSummary(
                self._name, replace(self._counts), time.monotonic() - self._started_at, written=self._writer is not None
            )
            self._writer, self._name = None, None
            self.summaries.append(summary)
            counts = summary.counts.describe(self.config.max_command_age_s)
            if summary.written:
                self._say(f"episode {summary.name}: stopped after {summary.duration_s:.1f} s; {counts}")
            else:
                self._say(
                    f"episode {summary.name}: nothing recorded in {summary.duration_s:.1f} s "
                    f"({summary.counts.color} color, {summary.counts.depth} depth images and "
                    f"{summary.counts.commands} commands received; {counts})"
                )
            return summary

    def _new_name(self) -> str:
        base = "ros-" + time.strftime("%Y%m%d-%H%M%S")
        name, n = base, 1
        while (self.root / "episodes" / name).exists() or any(s.name == name for s in self.summaries):
            n += 1
            name = f"{base}-{n}"
        return name

    def on_message(self, role: str) -> None:
        """Count one color or depth image as it arrives."""
        with self._lock:
            if self._name is not None:
                setattr(self._counts, role, getattr(self._counts, role) + 1)

    def on_command(self, command: Command) -> None:
        with self._lock:
            self._history.add(command)
            self._history.forget_before(command.time_s)
            if self._name is not None:
                self._counts.commands += 1

    def on_camera_info(self, msg) -> None:
        with self._lock:
            self._intrinsics = camera_info_to_intrinsics(msg) or self._intrinsics

    def on_pair(self, color_msg, depth_msg, received_s: float) -> None:
        """A color + depth pair was complete at `received_s` (ROS time): label it and write it, or count the drop."""
        with self._lock:
            if self._name is None:
                return
            counts = self._counts
            counts.pairs += 1
            command = self._history.label_for(received_s)
            if command is None:
                counts.stale_command += 1
                return
            try:
                rgb, depth_mm = color_to_rgb(color_msg), depth_to_millimetres(depth_msg)
            except ImageError as err:
                counts.unreadable += 1
                self._warn_once("decode", f"dropping frames: {err}")
                return
            if rgb.shape[:2] != depth_mm.shape:
                counts.size_mismatch += 1
                self._warn_once(
                    "aligned",
                    f"dropping frames: depth images are {depth_mm.shape[1]}x{depth_mm.shape[0]} "
                    f"but color images are {rgb.shape[1]}x{rgb.shape[0]}; record depth aligned "
                    "to color (realsense-ros align_depth:=true)",
                )
                return
            if self._writer is None:
                self._writer = self._open_episode(rgb.shape, color_msg, depth_msg)
            elif rgb.shape != self._writer.meta.color_shape:
                counts.size_mismatch += 1
                self._warn_once(
                    "resized",
                    f"dropping frames: images changed size to {rgb.shape[1]}x{rgb.shape[0]} "
                    "mid-episode; stop and start a new episode",
                )
                return
            stamp_s = header_stamp_s(color_msg) or received_s
            self._writer.append(rgb, depth_mm, command.angular_velocity_radps, command.linear_velocity_mps, stamp_s)
            counts.written += 1

    def _open_episode(self, color_shape, color_msg, depth_msg) -> EpisodeWriter:
        topics = self.config.topics
        meta = EpisodeMeta(
            source=self.config.source,
            environment=self.config.environment,
            family=self.config.family,
            color_shape=tuple(color_shape),
            depth_shape=tuple(color_shape[:2]),
            depth_scale_m=0.001,
            intrinsics=self._intrinsics,
            extra={
                "topics": topics.by_role(),
                "max_command_age_s": self.config.max_command_age_s,
                "slop_s": self.config.slop_s,
                "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "encodings": {
                    "color": color_msg.format if is_compressed(color_msg) else color_msg.encoding,
                    "depth": depth_msg.encoding,
                },
            },
        )
        return EpisodeWriter(self.root, self._name, meta, fsync_every=self.config.fsync_every)

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self._say(f"episode {self._name}: {text}")

    def silent_roles(self) -> list[str]:
        """Roles that sent nothing since the episode began, once it is older than the warning delay."""
        with self._lock:
            if self._name is None or time.monotonic() - self._started_at < self.config.silence_warning_s:
                return []
            counts = self._counts
            return [
                role
                for role, n in (("color", counts.color), ("depth", counts.depth), ("command", counts.commands))
                if n == 0
            ]


CAMERA_INFO_WAIT_S = 3.0  # the first episode waits this long for intrinsics


def image_callbacks(recorder: EpisodeRecorder, clock_s: Callable[[], float], say) -> dict:
    """role -> callback(msg) for the color and depth subscriptions: count, pair, label, write."""
    config = recorder.config
    pairer = StampPairer(config.slop_s, config.queue_size)

    def on_image(role):
        def callback(msg):
            recorder.on_message(role)
            pair = pairer.add(role, msg, header_stamp_s(msg))
            if pair is None:
                return
            try:
                recorder.on_pair(*pair, clock_s())
            except Exception as err:  # report and keep recording; the frame is lost, not the node
                say(f"error writing a frame: {type(err).__name__}: {err}")

        return callback

    return {"color": on_image("color"), "depth": on_image("depth")}


def record_until_stopped(
    recorder: EpisodeRecorder,
    stop: threading.Event,
    say,
    alive: Callable[[], bool],
    start_hint: str,
    stop_hint: str,
    check_topics: Callable[[], None] = lambda: None,
) -> None:
    """Wait for intrinsics, start the first episode (unless idle), then show progress until `stop`
    is set or `alive()` turns false; ends the current episode on the way out. `check_topics()`
    may raise UserError when a topic stays silent (ROS 1: published with the wrong type)."""
    topics = recorder.config.topics
    try:
        if (
            topics.camera_info
            and not wait_until(lambda: recorder.has_intrinsics, CAMERA_INFO_WAIT_S, stop)
            and not stop.is_set()
        ):
            say(
                f"no camera_info on {topics.camera_info} within {CAMERA_INFO_WAIT_S:g} s; "
                "episodes record no intrinsics until it comes"
            )
        if recorder.config.start_idle:
            say(f"idle: start an episode with {start_hint}")
        else:
            recorder.start()
        say(f"stop an episode with {stop_hint}; Ctrl-C ends the recorder")
        _show_progress(recorder, stop, alive, check_topics, say)
    finally:
        recorder.stop()


def wait_until(condition, timeout_s: float, stop: threading.Event) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if stop.wait(0.05) or time.monotonic() > deadline:
            return False
    return True


def _show_progress(recorder: EpisodeRecorder, stop: threading.Event, alive, check_topics, say) -> None:
    """Show progress while recording; warn once per episode about topics that stay silent."""
    topics = recorder.config.topics
    bar, shown, warned_for = None, None, None
    try:
        while not stop.wait(0.5) and alive():
            name = recorder.episode_name
            if name != shown:
                if bar is not None:
                    bar.close()
                bar = tqdm(desc=name, unit=" frames", disable=None, leave=False) if name else None
                shown = name
            if bar is not None:
                counts = recorder.counts()
                bar.update(counts.written - bar.n)
                bar.set_postfix(dropped=counts.dropped, refresh=False)
            silent = recorder.silent_roles()
            if silent and warned_for != name:
                warned_for = name
                check_topics()  # a topic published with the wrong type ends the recorder here
                say(
                    f"episode {name}: nothing received yet on "
                    + ", ".join(getattr(topics, role) for role in silent)
                    + "; is the camera / teleop running?"
                )
    finally:
        if bar is not None:
            bar.close()
