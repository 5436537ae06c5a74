"""ROS 2 (Jazzy) through rclpy: import it with one clear error, run a node in its own context,
and check the graph before subscribing.

rclpy comes from PyPI's `ros-jazzy-*` wheels in a virtual environment without system site
packages (Debian's ROS 1 message packages would shadow ROS 2's), or from a sourced
/opt/ros/jazzy/setup.bash. Nothing here imports rclpy at import time.

    with Ros2Node("fusionnav_node", ros_arguments) as ros:   # rclpy.init(--ros-args ...), a spinning executor
        types = ros.wait_for_topics(topics, timeout_s)         # role -> type, or one clear UserError
        ros.node.create_subscription(...)
"""

from __future__ import annotations

import importlib
import os
import threading
import time
from types import ModuleType

from fusionnav.errors import UserError
from fusionnav.ros.topics import OPTION_FOR_ROLE, check_topic_type

ROS2_PIP_PACKAGES = (
    "ros-jazzy-rclpy[fastrtps]",
    "ros-jazzy-sensor-msgs",
    "ros-jazzy-geometry-msgs",
    "ros-jazzy-std-msgs",
    "ros-jazzy-std-srvs",
)
DEFAULT_TOPIC_WAIT_S = 10.0


def import_ros2(module_name: str) -> ModuleType:
    """Import a ROS 2 Python module (`rclpy`, `sensor_msgs.msg`, ...), or raise one clear UserError."""
    try:
        return importlib.import_module(module_name)
    except ImportError as err:
        raise UserError(
            f"cannot import ROS 2's {module_name} ({err}); make a virtual environment without system site "
            f"packages and 'pip install {' '.join(ROS2_PIP_PACKAGES)}' and fusionnav into it, or source "
            "/opt/ros/jazzy/setup.bash"
        ) from None


def message_class(type_name: str) -> type:
    """The rclpy class of a message type in ROS 1 spelling: 'sensor_msgs/Image' -> sensor_msgs.msg.Image."""
    package, name = type_name.split("/")
    return getattr(import_ros2(f"{package}.msg"), name)


def ros2_type_name(type_name: str) -> str:
    """'sensor_msgs/Image' -> 'sensor_msgs/msg/Image', as the ROS 2 graph names types."""
    package, name = type_name.split("/")
    return f"{package}/msg/{name}"


def discovery_scope() -> str:
    """Where this process looks for other nodes, for error messages."""
    return (
        f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}, "
        f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')}"
    )


class Ros2Node:
    """One rclpy node in its own context, spun by an executor thread; rclpy's signal handlers stay
    off so that Ctrl-C and SIGTERM reach fusionnav, which stops the base before the node goes."""

    def __init__(self, name: str, ros_arguments: list[str] | tuple[str, ...] = ()):
        self.rclpy = import_ros2("rclpy")
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.context = self.rclpy.Context()
        try:
            self.rclpy.init(
                args=["fusionnav", *ros_arguments], context=self.context, signal_handler_options=SignalHandlerOptions.NO
            )
            self.node = self.rclpy.create_node(name, context=self.context)
        except Exception as err:  # rclpy's errors for bad --ros-args or an invalid name
            self._shutdown()
            raise UserError(f"ROS 2 refused to start node {name!r}: {str(err).splitlines()[0]}") from None
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._spinner = threading.Thread(target=self._spin, name="ros2-spin", daemon=True)
        self._spinner.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # the context was shut down under it: nothing more to deliver
            pass

    def __enter__(self) -> Ros2Node:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def name(self) -> str:
        return self.node.get_fully_qualified_name()

    def ok(self) -> bool:
        return self.context.ok()

    def now_s(self) -> float:
        """The node's clock (ROS time: wall time, or /clock with use_sim_time), in seconds."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def parameter(self, name: str, default):
        """Declare parameter `name` (any type, so that `-p rate:=5` works for a float) and return its value."""
        from rcl_interfaces.msg import ParameterDescriptor

        value = self.node.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True)).value
        return default if value is None else value

    def wait_for_topics(self, topics: dict[str, str], timeout_s: float = DEFAULT_TOPIC_WAIT_S) -> dict[str, str]:
        """role -> message type (ROS 1 spelling) of each topic (names after remapping), once each has a
        publisher. Raises UserError for a topic of the wrong type, for topics still missing after
        `timeout_s`, naming the nodes that are visible, or when no other node is visible at all."""
        wanted = {role: self.node.resolve_topic_name(topic) for role, topic in topics.items()}
        deadline = time.monotonic() + timeout_s
        while True:
            published = dict(self.node.get_topic_names_and_types())
            found = {}
            for role, topic in wanted.items():
                if topic in published and self.node.count_publishers(topic) > 0:
                    found[role] = check_topic_type(role, topic, published[topic][0])
            if len(found) == len(wanted) or time.monotonic() > deadline:
                break
            time.sleep(0.1)
        missing = [role for role in wanted if role not in found]
        if not missing:
            return found
        others = sorted(
            f"{namespace.rstrip('/')}/{name}"
            for name, namespace in self.node.get_node_names_and_namespaces()
            if f"{namespace.rstrip('/')}/{name}" != self.name
        )
        if not others:
            raise UserError(
                f"no other ROS 2 node is visible after {timeout_s:g} s ({discovery_scope()}); start the camera "
                "driver, or set ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE to reach the robot's graph"
            )
        role = missing[0]
        raise UserError(
            f"nothing publishes {wanted[role]} after {timeout_s:g} s (nodes seen: {', '.join(others)}); "
            f"start its publisher, or pass {OPTION_FOR_ROLE[role]} or --ros-args -r {wanted[role]}:=TOPIC"
        )

    def close(self) -> None:
        if hasattr(self, "executor"):
            self.executor.shutdown(timeout_sec=1.0)
            self._spinner.join(2.0)  # a spin thread left running aborts the process at exit
        if hasattr(self, "node"):
            self.node.destroy_node()
        self._shutdown()

    def _shutdown(self) -> None:
        if self.context.ok():
            self.rclpy.shutdown(context=self.context)
