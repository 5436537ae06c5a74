"""The ROS 2 control node: the rclpy adapter of `fusionnav.ros.control`, the same loop, pairing and
safety as the ROS 1 node (`fusionnav.ros.node`).

    color + aligned depth (best effort, any publisher's QoS) --(StampPairer)--> PairFrameSource
        -> ControlLoop (policy, clamp, Eq. 9, watchdog) -> TwistBase --> /cmd_vel (Twist or TwistStamped)

Settings come from flags, else from the node's ROS 2 parameters of the same name
(`--ros-args -p rate:=5.0`), else the defaults; `--ros-args -r /cmd_vel:=/base/cmd_vel` remaps.
Watchdog stops and faults go to the node's logger, and so to /rosout. Every way out (Ctrl-C,
SIGTERM, camera silent, bad encoding, the context shut down) publishes a zero Twist.
"""

from __future__ import annotations

import threading
from dataclasses import fields

from fusionnav.ros.control import (
    MiddlewareLogHandler,
    NodeSettings,
    PairFrameSource,
    TwistBase,
    middleware_logger,
    run_control_loop,
)
from fusionnav.ros.ros2_env import DEFAULT_TOPIC_WAIT_S, Ros2Node, import_ros2, message_class
from fusionnav.ros.topics import ROS2_COLOR_TOPIC, ROS2_DEPTH_TOPIC

ROS2_DEFAULTS = NodeSettings(color_topic=ROS2_COLOR_TOPIC, depth_topic=ROS2_DEPTH_TOPIC)


def image_qos(depth: int):
    """Best effort: takes images from a reliable publisher and from a best-effort (sensor data) one."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT)


def subscribe_pairs(ros: Ros2Node, settings: NodeSettings, source: PairFrameSource, wait_s: float):
    """Wait for the camera topics, subscribe, and put each pair into `source`; returns the unsubscriber."""
    topics = {"color": settings.color_topic, "depth": settings.depth_topic}
    types = ros.wait_for_topics(topics, wait_s)
    callbacks = source.image_callbacks(settings, ros.now_s)
    subscriptions = [
        ros.node.create_subscription(message_class(types[role]), topic, callbacks[role], image_qos(settings.queue_size))
        for role, topic in topics.items()
    ]
    return lambda: [ros.node.destroy_subscription(subscription) for subscription in subscriptions]


def twist_publisher(ros: Ros2Node, settings: NodeSettings):
    """publish_twist(linear, angular) on the command topic, as Twist or TwistStamped (reliable, depth 10)."""
    geometry_msgs = import_ros2("geometry_msgs.msg")
    kind = geometry_msgs.TwistStamped if settings.cmd_vel_stamped else geometry_msgs.Twist
    publisher = ros.node.create_publisher(kind, settings.cmd_vel_topic, 10)

    def publish(linear_mps: float, angular_radps: float) -> None:
        msg = kind()
        twist = msg.twist if settings.cmd_vel_stamped else msg
        if settings.cmd_vel_stamped:
            msg.header.stamp = ros.node.get_clock().now().to_msg()
        twist.linear.x, twist.angular.z = float(linear_mps), float(angular_radps)
        publisher.publish(msg)

    return publish


def wheels_publisher(ros: Ros2Node, settings: NodeSettings):
    """publish_wheels(left, right) as std_msgs/Float32MultiArray, or None when not asked for."""
    if not settings.wheel_velocities_topic:
        return None
    array = import_ros2("std_msgs.msg").Float32MultiArray
    publisher = ros.node.create_publisher(array, settings.wheel_velocities_topic, 10)
    return lambda left, right: publisher.publish(array(data=[float(left), float(right)]))


def run_ros2_node(
    run: str,
    flags: dict,
    node_name: str = "fusionnav_node",
    duration_s: float | None = None,
    stop: threading.Event | None = None,
    ros_arguments: list[str] = (),
    topic_wait_s: float = DEFAULT_TOPIC_WAIT_S,
):
    """Run the ROS 2 control node until stopped; returns the loop's LoopStats. Raises UserError on failure.

    `ros_arguments` are ROS 2's (`--ros-args -p rate:=5.0 -r /cmd_vel:=/base/cmd_vel -r __node:=NAME`)."""
    with Ros2Node(node_name, ros_arguments) as ros:
        logger = ros.node.get_logger()
        log = middleware_logger(
            "ros2",
            MiddlewareLogHandler(logger.info, logger.warning, logger.error),
        )
        parameters = {f.name: ros.parameter(f.name, getattr(ROS2_DEFAULTS, f.name)) for f in fields(NodeSettings)}
        settings = NodeSettings.resolve(flags, lambda name, default: parameters[name], ROS2_DEFAULTS)
        source = PairFrameSource(lambda: None if ros.ok() else "ROS 2 shut the node down")
        base = TwistBase(twist_publisher(ros, settings), wheels_publisher(ros, settings))
        return run_control_loop(
            run,
            settings,
            source,
            base,
            log,
            ros.name,
            lambda: subscribe_pairs(ros, settings, source, topic_wait_s),
            duration_s,
            stop,
            resolve_topic=ros.node.resolve_topic_name,  # -r /cmd_vel:=/base/cmd_vel shows /base/cmd_vel
        )
