"""`fusionnav ros ...`: the ROS 1 commands. `record` lives here; the control node joins as `ros node`.

Each subcommand has an `_add_<name>` function that adds its parser, and a `_run_<name>` handler
that turns options into a config for the library function that does the work.
`add_pairing_arguments` is shared with `fusionnav import-bag`, which follows the same rule.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from fusionnav.robot.cli import add_ros_node_parser
from fusionnav.ros.pairing import DEFAULT_MAX_COMMAND_AGE_S, DEFAULT_SLOP_S
from fusionnav.ros.topics import DEFAULT_COLOR_TOPIC, DEFAULT_COMMAND_TOPIC, DEFAULT_DEPTH_TOPIC, CameraTopics

RECORD_DESCRIPTION = """\
Record teleoperation on a real robot over ROS 1: color, aligned depth and the commanded
velocity, in sync, as episodes in DATA (the format every fusionnav command reads).

Run it beside the camera driver and your teleop node, for example:
  roslaunch realsense2_camera rs_camera.launch align_depth:=true
  rosrun teleop_twist_keyboard teleop_twist_keyboard.py
  fusionnav ros record --out data/lab --environment "lab corridor"

Each synchronized color + depth pair is labelled with the most recent command on the command
topic if it is at most --max-command-age old; pairs without one (nobody steering) are dropped
and counted. Every frame is on disk once written: killing the recorder loses nothing written.

Episodes: the first starts at once (with --idle, on a start signal) and each ends on
  rosservice call /fusionnav_recorder/stop                            (.../start begins the next)
  rostopic pub -1 /fusionnav_recorder/recording std_msgs/Bool false   (true begins the next)
  Ctrl-C or SIGTERM, which also ends the recorder.

Needs ROS 1's Python packages (Debian: apt-get install python3-rospy python3-sensor-msgs
python3-geometry-msgs python3-std-srvs python3-message-filters) and a reachable master
(ROS_MASTER_URI, ROS_IP).
"""


def register(subparsers, formatter_class) -> None:
    """Add the `ros` command group and its subcommands."""
    ros = subparsers.add_parser(
        "ros", help="ROS 1: record teleoperation on a robot, or drive it with a policy", formatter_class=formatter_class,
        description="ROS 1 commands for a real robot. See 'fusionnav ros SUBCOMMAND --help'.")
    commands = ros.add_subparsers(dest="ros_command", metavar="SUBCOMMAND")
    commands.required = True
    _add_record(commands, formatter_class)
    add_ros_node_parser(commands, formatter_class)


def positive_float(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, not {text}")
    return value


def add_pairing_arguments(parser: argparse.ArgumentParser) -> None:
    """Topic and pairing options, shared by `ros record` and `import-bag`."""
    group = parser.add_argument_group("topics and pairing")
    group.add_argument("--color-topic", default=DEFAULT_COLOR_TOPIC, metavar="TOPIC",
                       help="sensor_msgs/Image (rgb8, bgr8) or CompressedImage (JPEG/PNG)")
    group.add_argument("--depth-topic", default=DEFAULT_DEPTH_TOPIC, metavar="TOPIC",
                       help="sensor_msgs/Image aligned to color: 16UC1 millimetres or 32FC1 metres")
    group.add_argument("--command-topic", default=DEFAULT_COMMAND_TOPIC, metavar="TOPIC",
                       help="geometry_msgs/Twist or TwistStamped; angular.z and linear.x are the labels")
    group.add_argument("--camera-info-topic", default=None, metavar="TOPIC",
                       help="sensor_msgs/CameraInfo for the intrinsics; default: beside the color topic; '' for none")
    group.add_argument("--max-command-age", type=positive_float, default=DEFAULT_MAX_COMMAND_AGE_S, metavar="S",
                       help="a frame takes the latest command only if it is at most this old (seconds)")
    group.add_argument("--slop", type=positive_float, default=DEFAULT_SLOP_S, metavar="S",
                       help="color and depth header stamps may differ by this much to pair (seconds)")


def topics_from_args(args: argparse.Namespace) -> CameraTopics:
    return CameraTopics(color=args.color_topic, depth=args.depth_topic, command=args.command_topic,
                        camera_info=args.camera_info_topic)


def _add_record(commands, formatter_class) -> None:
    record = commands.add_parser("record", help="record teleoperation episodes from live topics",
                                 description=RECORD_DESCRIPTION, formatter_class=formatter_class)
    record.add_argument("--out", required=True, type=Path, metavar="DATA",
                        help="dataset directory (created if new; an existing fusionnav dataset gains episodes)")
    record.add_argument("--environment", default="", help="free text stored with each episode, e.g. 'lab corridor 2'")
    record.add_argument("--family", default="real", help="environment family stored with each episode")
    record.add_argument("--idle", action="store_true", help="do not record until a start service call or topic message")
    add_pairing_arguments(record)
    node = record.add_argument_group("node")
    node.add_argument("--node-name", default="fusionnav_recorder",
                      help="ROS node name; its services and topic live under it")
    node.add_argument("--queue-size", type=int, default=10, metavar="N",
                      help="images per topic the synchronizer holds while matching stamps")
    node.add_argument("--fsync-every", type=int, default=30, metavar="N",
                      help="force frames to the disk every N frames (0: only when an episode ends)")
    record.set_defaults(func=_run_record, takes_ros_arguments=True)


def _run_record(args: argparse.Namespace) -> int:
    from fusionnav.ros.recorder import RecorderConfig, run_recorder

    config = RecorderConfig(out=args.out, topics=topics_from_args(args), max_command_age_s=args.max_command_age,
                            slop_s=args.slop, queue_size=args.queue_size, environment=args.environment,
                            family=args.family, start_idle=args.idle, node_name=args.node_name,
                            fsync_every=args.fsync_every, ros_arguments=tuple(getattr(args, "ros_arguments", ())))
    summaries = run_recorder(config)
    written = [s for s in summaries if s.written]
    frames = sum(s.counts.written for s in written)
    dropped = sum(s.counts.dropped for s in summaries)
    print(f"recorded {len(written)} episodes, {frames} frames ({dropped} dropped) into {args.out}")
    return 0
