"""The ROS 1 control node: the same control loop as `fusionnav drive`, with ROS as source and base.

    color + aligned depth topics --(StampPairer)--> PairFrameSource
        -> ControlLoop (policy, clamp, Eq. 9, watchdog) -> TwistBase --> /cmd_vel (Twist or TwistStamped)
                                                                    \\-> wheel velocities (optional)

This module is the rospy adapter of `fusionnav.ros.control`, which the ROS 2 node shares.
Settings come from flags, else from the node's private ROS parameters (`~rate`, `~color_topic`,
...), else the defaults. Watchdog stops and faults go to /rosout through rospy's logger. Every
way out (Ctrl-C, SIGTERM, camera silent, bad encoding, the master gone, ROS shutting the node
down) publishes a zero Twist.
"""

from __future__ import annotations

import threading

from fusionnav.ros.control import (
    MiddlewareLogHandler,
    NodeSettings,
    PairFrameSource,
    TwistBase,
    middleware_logger,
    run_control_loop,
)
from fusionnav.ros.env import import_ros, master_uri, message_class, require_master, resolve_topic_types
from fusionnav.ros.topics import CameraTopics

MASTER_CHECK_PERIOD_S = 1.0


class MasterWatch:
    """Notices, once a second, when the ROS master stops answering; `health()` then says so."""

    def __init__(self):
        self._rosgraph = import_ros("rosgraph")
        self._rospy = import_ros("rospy")
        self._uri = master_uri()
        self._lost: str | None = None
        self._closed = threading.Event()
        threading.Thread(target=self._watch, name="master-watch", daemon=True).start()

    def _watch(self) -> None:
        while not self._closed.wait(MASTER_CHECK_PERIOD_S):
            if not self._rosgraph.is_master_online(master_uri=self._uri):
                self._lost = f"the ROS master at {self._uri} stopped answering; restart roscore and the node"
                return

    def health(self) -> str | None:
        if self._lost:
            return self._lost
        if self._rospy.is_shutdown():
            return "ROS shut the node down (did another node take its name?)"
        return None

    def close(self) -> None:
        self._closed.set()


def subscribe_pairs(rospy, settings: NodeSettings, source: PairFrameSource) -> list:
    """Subscribe to color and depth; each pair goes to `source`. Returns the subscribers."""
    types = resolve_topic_types(CameraTopics(settings.color_topic, settings.depth_topic, "", ""))
    callbacks = source.image_callbacks(settings, rospy.get_time)
    options = {"queue_size": settings.queue_size, "buff_size": 2**24, "tcp_nodelay": True}
    return [
        rospy.Subscriber(topic, message_class(types[role]), callbacks[role], **options)
        for role, topic in (("color", settings.color_topic), ("depth", settings.depth_topic))
    ]


def twist_publisher(rospy, settings: NodeSettings):
    """publish_twist(linear, angular) on the command topic, as Twist or TwistStamped."""
    geometry_msgs = import_ros("geometry_msgs.msg")
    kind = geometry_msgs.TwistStamped if settings.cmd_vel_stamped else geometry_msgs.Twist
    publisher = rospy.Publisher(settings.cmd_vel_topic, kind, queue_size=10)

    def publish(linear_mps: float, angular_radps: float) -> None:
        msg = kind()
        twist = msg.twist if settings.cmd_vel_stamped else msg
        if settings.cmd_vel_stamped:
            msg.header.stamp = rospy.Time.now()
        twist.linear.x, twist.angular.z = linear_mps, angular_radps
        publisher.publish(msg)

    return publish


def wheels_publisher(rospy, settings: NodeSettings):
    """publish_wheels(left, right) as std_msgs/Float32MultiArray, or None when not asked for."""
    if not settings.wheel_velocities_topic:
        return None
    array = import_ros("std_msgs.msg").Float32MultiArray
    publisher = rospy.Publisher(settings.wheel_velocities_topic, array, queue_size=10)
    return lambda left, right: publisher.publish(array(data=[left, right]))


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
    rospy = import_ros("rospy")
    require_master()
    rospy.init_node(node_name, argv=["fusionnav", *ros_arguments], disable_signals=True)
    logger = middleware_logger(
        "ros1",
        MiddlewareLogHandler(rospy.loginfo, rospy.logwarn, rospy.logerr),
    )
    watch = MasterWatch()
    try:
        settings = NodeSettings.resolve(flags, lambda name, default: rospy.get_param(f"~{name}", default))
        source = PairFrameSource(watch.health)

        def subscribe():
            subscribers = subscribe_pairs(rospy, settings, source)
            return lambda: [subscriber.unregister() for subscriber in subscribers]

        base = TwistBase(twist_publisher(rospy, settings), wheels_publisher(rospy, settings))
        return run_control_loop(
            run,
            settings,
            source,
            base,
            logger,
            rospy.get_name(),
            subscribe,
            duration_s,
            stop,
            resolve_topic=rospy.resolve_name,  # remappings applied: /cmd_vel:=/base/cmd_vel shows /base/cmd_vel
        )
    finally:
        watch.close()
        rospy.signal_shutdown("fusionnav node stopped")
