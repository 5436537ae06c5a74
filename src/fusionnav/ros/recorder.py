"""The ROS 1 teleoperation recorder: a rospy node that writes episodes while a person drives the robot.

It subscribes to color and aligned depth, the velocity command topic and camera_info, and hands
every message to `fusionnav.ros.recording`, whose episode logic the ROS 2 recorder shares.

Episodes start and stop with the node's services `~start` and `~stop` (std_srvs/Trigger), its
topic `~recording` (std_msgs/Bool, e.g. from a joystick button), and end on Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import signal
import threading

from tqdm import tqdm

from fusionnav.ros.env import import_ros, master_uri, message_class, require_master, resolve_topic_types
from fusionnav.ros.pairing import twist_to_command
from fusionnav.ros.recording import (
    EpisodeRecorder,
    EpisodeSummary,
    RecorderConfig,
    image_callbacks,
    record_until_stopped,
)


def run_recorder(config: RecorderConfig, say=tqdm.write) -> list[EpisodeSummary]:
    """Run the recorder node until Ctrl-C / SIGTERM (or ROS shuts it down); return the episodes' summaries."""
    rospy = import_ros("rospy")
    std_msgs, std_srvs = import_ros("std_msgs.msg"), import_ros("std_srvs.srv")
    require_master()
    recorder = EpisodeRecorder(config, say)  # refuses a --out that is not a dataset
    rospy.init_node(config.node_name, argv=["fusionnav", *config.ros_arguments], disable_signals=True)
    topics = config.topics
    types = resolve_topic_types(topics)

    big = {"queue_size": config.queue_size, "buff_size": 2**24, "tcp_nodelay": True}
    for role, callback in image_callbacks(recorder, rospy.get_time, say).items():
        rospy.Subscriber(getattr(topics, role), message_class(types[role]), callback, **big)
    rospy.Subscriber(
        topics.command,
        message_class(types["command"]),
        lambda msg: recorder.on_command(twist_to_command(msg, rospy.get_time())),
        queue_size=10,
        tcp_nodelay=True,
    )
    if topics.camera_info:
        rospy.Subscriber(topics.camera_info, message_class(types["camera_info"]), recorder.on_camera_info, queue_size=1)

    def start_service(_request):
        return std_srvs.TriggerResponse(success=True, message=recorder.start())

    def stop_service(_request):
        summary = recorder.stop()
        if summary is None:
            return std_srvs.TriggerResponse(success=False, message="not recording")
        return std_srvs.TriggerResponse(success=True, message=f"{summary.name}: {summary.counts.written} frames")

    def control_topic(msg):
        recorder.start() if msg.data else recorder.stop()

    node = rospy.get_name()
    rospy.Service(f"{node}/start", std_srvs.Trigger, start_service)
    rospy.Service(f"{node}/stop", std_srvs.Trigger, stop_service)
    rospy.Subscriber(f"{node}/recording", std_msgs.Bool, control_topic, queue_size=10)

    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    say(f"{node} on {master_uri()}: color {topics.color}, depth {topics.depth}, command {topics.command}")
    try:
        record_until_stopped(
            recorder,
            stop,
            say,
            alive=lambda: not rospy.is_shutdown(),
            check_topics=lambda: resolve_topic_types(topics),
            start_hint=f"'rosservice call {node}/start' or 'rostopic pub -1 {node}/recording std_msgs/Bool true'",
            stop_hint=f"'rosservice call {node}/stop'",
        )
        if not stop.is_set():
            say(f"ROS shut {node} down (did another node take its name?)")
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        rospy.signal_shutdown("recorder stopped")
    return recorder.summaries
