"""The control node's parts that do not depend on the middleware: ROS 1 (`ros.node`) and ROS 2
(`ros.ros2_node`) build the same loop from them and differ only in how messages come and go.

    color + depth callbacks -> StampPairer -> PairFrameSource.put        (the adapter's subscriptions)
        ControlLoop (policy, clamp, Eq. 9, watchdog) -> TwistBase -> publish_twist / publish_wheels

Only the newest pair is kept, and it is decoded (`fusionnav.ros.images`) only when the loop takes
it. The loop's log lines (watchdog stops and resumes) go to the middleware's logger, and so to
/rosout, through `MiddlewareLogHandler`. Every way out publishes a zero Twist.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, fields

from fusionnav.robot.base import STOP, DriveCommand
from fusionnav.robot.frames import Frame, FrameSourceError
from fusionnav.robot.spec import PAPER_ROBOT
from fusionnav.ros.pairing import DEFAULT_SLOP_S, StampPairer, header_stamp_s
from fusionnav.ros.topics import DEFAULT_COLOR_TOPIC, DEFAULT_COMMAND_TOPIC, DEFAULT_DEPTH_TOPIC

FINAL_STOP_FLUSH_S = 0.3  # time for the last zero Twist to leave before the node shuts down


@dataclass
class NodeSettings:
    """What the node can be told; each field is also a ROS parameter of the node (`~<name>` in ROS 1)."""

    rate: float = PAPER_ROBOT.control_hz  # Hz
    linear_velocity: float = PAPER_ROBOT.linear_velocity_mps  # m/s
    max_angular_velocity: float = PAPER_ROBOT.max_angular_velocity_radps  # rad/s
    frame_timeout: float = PAPER_ROBOT.frame_timeout_s  # s
    wheel_radius: float = PAPER_ROBOT.wheel_radius_m  # m
    half_track: float = PAPER_ROBOT.half_track_m  # m
    modality: str = ""  # '' = the run's own
    onnx_providers: str = ""  # comma-separated ONNX Runtime providers; '' = the CPU
    color_topic: str = DEFAULT_COLOR_TOPIC
    depth_topic: str = DEFAULT_DEPTH_TOPIC
    cmd_vel_topic: str = DEFAULT_COMMAND_TOPIC
    cmd_vel_stamped: bool = False  # publish geometry_msgs/TwistStamped instead of Twist
    wheel_velocities_topic: str = ""  # '' = do not publish wheel velocities
    slop: float = DEFAULT_SLOP_S  # s between color and depth stamps of a pair
    queue_size: int = 10

    @classmethod
    def resolve(cls, flags: dict, get_param: Callable[[str, object], object], defaults: NodeSettings | None = None):
        """Flags that were given win, then `get_param(name, default)`, then `defaults` (else the class's)."""
        defaults = defaults or cls()
        values = {}
        for f in fields(cls):
            default = getattr(defaults, f.name)
            flag = flags.get(f.name)
            values[f.name] = flag if flag is not None else _as_type(get_param(f.name, default), type(default))
        return cls(**values)


def _as_type(value, kind: type):
    if kind is bool and isinstance(value, str):
        return value.strip().lower() in ("1", "true", "yes", "on")
    return kind(value)


class PairFrameSource:
    """The newest color + depth pair, put by the adapter's callbacks and decoded when the loop takes it.

    `health()` is the adapter's check, called every period: a message when the middleware is gone
    for good (the master stopped answering, the node was shut down), else None.
    """

    def __init__(self, health: Callable[[], str | None] = lambda: None):
        self._health = health
        self._lock = threading.Lock()
        self._pair = None  # (color msg, depth msg, capture time on time.monotonic(), sequence)
        self._sequence = 0
        self._decoded: Frame | None = None
        self._error: str | None = None

    def put(self, color_msg, depth_msg, age_s: float) -> None:
        """A pair arrived now; its images were taken `age_s` ago (stamp to arrival, >= 0)."""
        captured_s = time.monotonic() - max(age_s, 0.0)
        with self._lock:
            self._sequence += 1
            self._pair = (color_msg, depth_msg, captured_s, self._sequence)

    def image_callbacks(self, settings: NodeSettings, now_s: Callable[[], float]) -> dict:
        """{'color': callback, 'depth': callback} for the adapter's subscriptions: messages are paired
        by header stamp (`settings.slop`) and each pair is put here, aged by the middleware's clock `now_s`."""
        pairer = StampPairer(settings.slop, settings.queue_size)

        def on_image(role):
            def callback(msg):
                pair = pairer.add(role, msg, header_stamp_s(msg))
                if pair is not None:
                    stamp_s = header_stamp_s(pair[0])
                    self.put(*pair, now_s() - stamp_s if stamp_s > 0 else 0.0)

            return callback

        return {"color": on_image("color"), "depth": on_image("depth")}

    def fail(self, message: str) -> None:
        self._error = message

    def latest(self) -> Frame | None:
        from fusionnav.ros.images import ImageError, color_to_rgb, depth_to_millimetres

        error = self._error or self._health()
        if error:
            raise FrameSourceError(error)
        with self._lock:
            pair = self._pair
        if pair is None:
            return None
        color_msg, depth_msg, captured_s, sequence = pair
        if self._decoded is None or self._decoded.sequence != sequence:
            try:
                color, depth_mm = color_to_rgb(color_msg), depth_to_millimetres(depth_msg)
            except ImageError as err:
                raise FrameSourceError(str(err)) from None
            self._decoded = Frame(color, depth_mm, 0.001, captured_s, sequence)
        return self._decoded

    def close(self) -> None:
        pass


class TwistBase:
    """Hands each command to the adapter's `publish_twist(linear m/s, angular rad/s)` and, if given,
    `publish_wheels(left rad/s, right rad/s)`; closing sends a zero Twist and waits for it to leave."""

    def __init__(
        self,
        publish_twist: Callable[[float, float], None],
        publish_wheels: Callable[[float, float], None] | None = None,
    ):
        self._publish_twist = publish_twist
        self._publish_wheels = publish_wheels

    def send(self, command: DriveCommand) -> bool:
        self._publish_twist(command.linear_velocity_mps, command.angular_velocity_radps)
        if self._publish_wheels is not None:
            self._publish_wheels(command.left_wheel_radps, command.right_wheel_radps)
        return True

    def close(self) -> None:
        self.send(STOP)
        time.sleep(FINAL_STOP_FLUSH_S)


class MiddlewareLogHandler(logging.Handler):
    """Sends log records to the middleware's logger (rospy.loginfo/logwarn/logerr, an rclpy node's
    logger's info/warning/error), which prints them and publishes them on /rosout."""

    def __init__(self, info: Callable[[str], None], warning: Callable[[str], None], error: Callable[[str], None]):
        super().__init__()
        self._info, self._warning, self._error = info, warning, error

    def emit(self, record: logging.LogRecord) -> None:
        try:
            text = record.getMessage()
            # One call site per severity: rclpy refuses a call site whose severity changes.
            if record.levelno >= logging.ERROR:
                self._error(text)
            elif record.levelno >= logging.WARNING:
                self._warning(text)
            else:
                self._info(text)
        except Exception:
            self.handleError(record)


def middleware_logger(name: str, handler: logging.Handler) -> logging.Logger:
    """A logger that writes only through `handler` (not to fusionnav's stderr lines as well)."""
    logger = logging.getLogger(f"fusionnav.robot.{name}")
    logger.handlers[:] = [handler]
    logger.propagate = False
    logger.setLevel(logging.INFO)
    return logger


def run_control_loop(
    run: str,
    settings: NodeSettings,
    source: PairFrameSource,
    base: TwistBase,
    logger: logging.Logger,
    node_name: str,
    subscribe: Callable[[], Callable[[], None]],
    duration_s: float | None = None,
    stop: threading.Event | None = None,
    resolve_topic: Callable[[str], str] = lambda topic: topic,
):
    """Subscribe (`subscribe()` returns the function that unsubscribes), load the policy and run the
    control loop on the adapter's source and base; returns the loop's LoopStats. The start line names
    each topic as `resolve_topic` (the middleware's, remappings applied) makes it.

    Whatever happens, the base gets a zero Twist last; a failure is logged through `logger` (so it
    reaches /rosout) before it propagates."""
    from fusionnav.policy import load_policy, parse_onnx_providers
    from fusionnav.robot.loop import ControlLoop, loop_parts_from

    unsubscribe = None
    try:
        unsubscribe = subscribe()
        config, drive = loop_parts_from(settings)
        policy = load_policy(run, settings.modality or None, parse_onnx_providers(settings.onnx_providers))
        logger.info(
            "%s: %s (%s) on %s + %s -> %s at %g Hz",
            node_name,
            run,
            policy.modality,
            resolve_topic(settings.color_topic),
            resolve_topic(settings.depth_topic),
            resolve_topic(settings.cmd_vel_topic),
            config.rate_hz,
        )
        return ControlLoop(source, policy, base, drive, config, logger=logger).run(duration_s=duration_s, stop=stop)
    except Exception as err:
        logger.error("%s", err)
        raise
    finally:
        if unsubscribe is not None:
            unsubscribe()
        source.close()
        base.close()
