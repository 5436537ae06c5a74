"""The ROS 1 control node: the same control loop as `fusionnav drive`, with ROS as source and base.

    color + aligned depth topics --(message_filters, approximate time)--> RosFrameSource
        -> ControlLoop (policy, clamp, Eq. 9, watchdog) -> RosTwistBase --> /cmd_vel (Twist)
                                                                       \\-> wheel velocities (optional)

Only the newest synchronized pair is kept, and it is decoded (NumPy, `fusionnav.ros.images`)
only when the loop takes it. Settings come from flags, else from the node's private ROS
parameters (`~rate`, `~color_topic`, ...), else the defaults. Every way out (Ctrl-C, SIGTERM,
camera silent, bad encoding, the master gone, ROS shutting the node down) publishes a zero Twist.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, fields

from fusionnav.robot.base import STOP, DriveCommand
from fusionnav.robot.frames import Frame, FrameSourceError
from fusionnav.robot.spec import PAPER_ROBOT
from fusionnav.ros.topics import DEFAULT_COLOR_TOPIC, DEFAULT_COMMAND_TOPIC, DEFAULT_DEPTH_TOPIC

log = logging.getLogger("fusionnav.robot")

MASTER_CHECK_PERIOD_S = 1.0
FINAL_STOP_FLUSH_S = 0.3  # time for the last zero Twist to leave before the node shuts down


@dataclass
class NodeSettings:
    """What the node can be told; each field is also the private ROS parameter `~<name>`."""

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
    wheel_velocities_topic: str = ""  # '' = do not publish wheel velocities
    slop: float = 0.02  # s between color and depth stamps of a pair
    queue_size: int = 10

    @classmethod
    def resolve(cls, flags: dict, get_param) -> NodeSettings:
        """Flags that were given win, then `get_param('~name', default)`."""
        values = {}
        for f in fields(cls):
            flag = flags.get(f.name)
            values[f.name] = flag if flag is not None else type(f.default)(get_param(f"~{f.name}", f.default))
        return cls(**values)


class RosFrameSource:
    """Newest synchronized color + depth pair from two topics, decoded on demand."""

    def __init__(self, rospy, settings: NodeSettings):
        from fusionnav.ros.env import import_ros, master_uri, message_class, resolve_topic_types
        from fusionnav.ros.topics import CameraTopics

        message_filters = import_ros("message_filters")
        self._rospy = rospy
        self._lock = threading.Lock()
        self._pair = None  # (color msg, depth msg, capture time on time.monotonic(), sequence)
        self._sequence = 0
        self._decoded: Frame | None = None
        self._error: str | None = None
        types = resolve_topic_types(CameraTopics(settings.color_topic, settings.depth_topic, "", ""))
        options = {"queue_size": settings.queue_size, "buff_size": 2**24, "tcp_nodelay": True}
        self._subscribers = [
            message_filters.Subscriber(settings.color_topic, message_class(types["color"]), **options),
            message_filters.Subscriber(settings.depth_topic, message_class(types["depth"]), **options),
        ]
        self._sync = message_filters.ApproximateTimeSynchronizer(self._subscribers, settings.queue_size, settings.slop)
        self._sync.registerCallback(self._on_pair)
        self._rosgraph = import_ros("rosgraph")
        self._master_uri = master_uri()
        self._closed = threading.Event()
        threading.Thread(target=self._watch_master, name="master-watch", daemon=True).start()

    def _on_pair(self, color_msg, depth_msg) -> None:
        arrived = time.monotonic()
        stamp = color_msg.header.stamp
        age_s = max(0.0, (self._rospy.Time.now() - stamp).to_sec()) if stamp.to_sec() > 0 else 0.0
        with self._lock:
            self._sequence += 1
            self._pair = (color_msg, depth_msg, arrived - age_s, self._sequence)

    def _watch_master(self) -> None:
        while not self._closed.wait(MASTER_CHECK_PERIOD_S):
            if not self._rosgraph.is_master_online(master_uri=self._master_uri):
                self._error = f"the ROS master at {self._master_uri} stopped answering; restart roscore and the node"
                return

    def latest(self) -> Frame | None:
        from fusionnav.ros.images import ImageError, color_to_rgb, depth_to_millimetres

        if self._error:
            raise FrameSourceError(self._error)
        if self._rospy.is_shutdown():
            raise FrameSourceError("ROS shut the node down (did another node take its name?)")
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
        self._closed.set()
        for subscriber in self._subscribers:
            subscriber.unregister()


class RosTwistBase:
    """Publishes each command as a geometry_msgs/Twist, and optionally [left, right] wheel rad/s."""

    def __init__(self, rospy, settings: NodeSettings):
        from fusionnav.ros.env import import_ros

        self._rospy = rospy
        self._twist_class = import_ros("geometry_msgs.msg").Twist
        self._twist = rospy.Publisher(settings.cmd_vel_topic, self._twist_class, queue_size=10)
        self._wheels = None
        if settings.wheel_velocities_topic:
            self._wheels_class = import_ros("std_msgs.msg").Float32MultiArray
            self._wheels = rospy.Publisher(settings.wheel_velocities_topic, self._wheels_class, queue_size=10)

    def send(self, command: DriveCommand) -> bool:
        twist = self._twist_class()
        twist.linear.x = command.linear_velocity_mps
        twist.angular.z = command.angular_velocity_radps
        self._twist.publish(twist)
        if self._wheels is not None:
            self._wheels.publish(self._wheels_class(data=[command.left_wheel_radps, command.right_wheel_radps]))
        return True

    def close(self) -> None:
        self.send(STOP)
        time.sleep(FINAL_STOP_FLUSH_S)


def run_node(
    run: str,
    flags: dict,
    node_name: str = "fusionnav_node",
    duration_s: float | None = None,
    stop: threading.Event | None = None,
    ros_arguments: list[str] = (),
):
    """Run the control node until stopped; returns the loop's LoopStats. Raises UserError on failure.

    `ros_arguments` are remappings as roslaunch passes them (`__name:=NAME`, `/cmd_vel:=/base/cmd_vel`)."""
    from fusionnav.policy import load_policy, parse_onnx_providers
    from fusionnav.robot.loop import ControlLoop, loop_parts_from
    from fusionnav.ros.env import import_ros, require_master

    rospy = import_ros("rospy")
    require_master()
    rospy.init_node(node_name, argv=["fusionnav", *ros_arguments], disable_signals=True)
    try:
        settings = NodeSettings.resolve(flags, rospy.get_param)
        config, drive = loop_parts_from(settings)
        policy = load_policy(run, settings.modality or None, parse_onnx_providers(settings.onnx_providers))
        base = RosTwistBase(rospy, settings)
        try:
            source = RosFrameSource(rospy, settings)
            try:
                log.info(
                    "%s: %s (%s) on %s + %s -> %s at %g Hz",
                    rospy.get_name(),
                    run,
                    policy.modality,
                    settings.color_topic,
                    settings.depth_topic,
                    settings.cmd_vel_topic,
                    config.rate_hz,
                )
                return ControlLoop(source, policy, base, drive, config).run(duration_s=duration_s, stop=stop)
            finally:
                source.close()
        finally:
            base.close()
    finally:
        rospy.signal_shutdown("fusionnav node stopped")
