"""The ROS 2 teleoperation recorder: the rclpy wiring of `fusionnav.ros.recording`, whose episode
logic, pairing rule and on-disk format the ROS 1 recorder shares.

Episodes start and stop with the node's services `~/start` and `~/stop` (std_srvs/srv/Trigger)
and its topic `~/recording` (std_msgs/msg/Bool), and end on Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import signal
import threading

from tqdm import tqdm

from fusionnav.ros.pairing import twist_to_command
from fusionnav.ros.recording import (
    EpisodeRecorder,
    EpisodeSummary,
    RecorderConfig,
    image_callbacks,
    record_until_stopped,
)
from fusionnav.ros.ros2_env import DEFAULT_TOPIC_WAIT_S, Ros2Node, import_ros2, message_class
from fusionnav.ros.ros2_node import image_qos


def run_ros2_recorder(
    config: RecorderConfig, say=tqdm.write, topic_wait_s: float = DEFAULT_TOPIC_WAIT_S
) -> list[EpisodeSummary]:
    """Run the recorder node until Ctrl-C / SIGTERM (or ROS 2 shuts it down); return the episodes' summaries."""
    import_ros2("rclpy")  # first: without it, std_msgs may be ROS 1's
    std_msgs, std_srvs = import_ros2("std_msgs.msg"), import_ros2("std_srvs.srv")
    recorder = EpisodeRecorder(config, say)  # refuses a --out that is not a dataset
    topics = config.topics
    with Ros2Node(config.node_name, config.ros_arguments) as ros:
        node = ros.node
        required = {role: topic for role, topic in topics.by_role().items() if role != "camera_info"}
        types = ros.wait_for_topics(required, topic_wait_s)  # camera_info may come later, or never
        for role, callback in image_callbacks(recorder, ros.now_s, say).items():
            node.create_subscription(
                message_class(types[role]), getattr(topics, role), callback, image_qos(config.queue_size)
            )
        node.create_subscription(
            message_class(types["command"]),
            topics.command,
            lambda msg: recorder.on_command(twist_to_command(msg, ros.now_s())),
            10,
        )
        if topics.camera_info:
            node.create_subscription(
                message_class("sensor_msgs/CameraInfo"), topics.camera_info, recorder.on_camera_info, image_qos(1)
            )

        def start_service(_request, response):
            response.success, response.message = True, recorder.start()
            return response

        def stop_service(_request, response):
            summary = recorder.stop()
            response.success = summary is not None
            response.message = f"{summary.name}: {summary.counts.written} frames" if summary else "not recording"
            return response

        node.create_service(std_srvs.Trigger, "~/start", start_service)
        node.create_service(std_srvs.Trigger, "~/stop", stop_service)
        node.create_subscription(
            std_msgs.Bool, "~/recording", lambda msg: recorder.start() if msg.data else recorder.stop(), 10
        )

        stop = threading.Event()
        previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
        name = ros.name
        say(f"{name}: color {topics.color}, depth {topics.depth}, command {topics.command}")
        try:
            record_until_stopped(
                recorder,
                stop,
                say,
                alive=ros.ok,
                start_hint=f"a call to the service {name}/start (std_srvs/srv/Trigger) or 'true' on {name}/recording",
                stop_hint=f"a call to {name}/stop",
            )
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    return recorder.summaries
