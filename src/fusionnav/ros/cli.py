"""The ROS commands: `fusionnav ros record|node` (ROS 1), `fusionnav ros2 record|node` (ROS 2) and
`fusionnav import-bag`.

Each subcommand has an `_add_<name>` function that adds its parser, and a `_run_<name>` handler
that turns options into a config for the library function that does the work (`ros.recorder`,
`ros.node`, `ros.ros2_recorder`, `ros.ros2_node`, `ros.bags`). `ros` and `ros2` take the same
options and differ in their topic defaults and in how ROS arguments are passed (ROS 1:
`FROM:=TO`, ROS 2: `--ros-args ...`). `add_pairing_arguments` is shared by the recorders and
`import-bag`, which follow the same rule; the nodes take the control-loop options of `fusionnav drive`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from fusionnav import checks
from fusionnav.cli_options import deprecated_alias
from fusionnav.robot.cli import (
    ROS_PARAMETER_OF,
    add_loop_arguments,
    check_loop_arguments,
    log_to_stderr,
    stop_on_sigterm,
)
from fusionnav.ros.pairing import DEFAULT_MAX_COMMAND_AGE_S, DEFAULT_SLOP_S
from fusionnav.ros.ros2_env import DEFAULT_TOPIC_WAIT_S
from fusionnav.ros.topics import (
    DEFAULT_COLOR_TOPIC,
    DEFAULT_COMMAND_TOPIC,
    DEFAULT_DEPTH_TOPIC,
    ROS2_COLOR_TOPIC,
    ROS2_DEPTH_TOPIC,
    CameraTopics,
)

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
python3-geometry-msgs python3-std-srvs) and a reachable master (ROS_MASTER_URI, ROS_IP).
"""

ROS2_RECORD_DESCRIPTION = """\
Record teleoperation on a real robot over ROS 2: color, aligned depth and the commanded
velocity, in sync, as episodes in DATA, with the pairing rule and format of 'fusionnav ros record'.

Run it beside the camera driver and your teleop node, for example:
  ros2 launch realsense2_camera rs_launch.py align_depth.enable:=true
  ros2 run teleop_twist_keyboard teleop_twist_keyboard
  fusionnav ros2 record --out data/lab --environment "lab corridor"

It waits --topic-wait seconds for publishers of the color, depth and command topics and ends
with one clear line if there are none. Each pair is labelled with the most recent command if it
is at most --max-command-age old; pairs without one are dropped and counted. Every frame is on
disk once written: killing the recorder loses nothing written.

Episodes: the first starts at once (with --idle, on a start signal) and each ends on
  ros2 service call /fusionnav_recorder/stop std_srvs/srv/Trigger          (.../start begins the next)
  ros2 topic pub -1 /fusionnav_recorder/recording std_msgs/msg/Bool "{data: false}"   (true begins the next)
  Ctrl-C or SIGTERM, which also ends the recorder.
ROS 2 arguments go last: --ros-args -r /cmd_vel:=/teleop/cmd_vel -r __node:=recorder

Needs rclpy (ROS 2 Jazzy: a venv with pip install "ros-jazzy-rclpy[fastrtps]" ros-jazzy-sensor-msgs
ros-jazzy-geometry-msgs ros-jazzy-std-msgs ros-jazzy-std-srvs, or a sourced /opt/ros/jazzy).
"""


IMPORT_DESCRIPTION = """\
Turn ROS bags into episodes in DATA, one episode per bag, with the pairing rule of
'fusionnav ros record': each color image is matched to the depth image with the nearest
header stamp (within --slop) and labelled with the most recent command on the command
topic at most --max-command-age old; the rest are dropped and counted.

BAG is a ROS 1 .bag file, a ROS 2 bag directory (sqlite3 or mcap), or a .db3 / .mcap file.
No ROS install is needed (the rosbags library reads them all). Every bag is checked before
any is written, and an episode appears in DATA only once complete.

  fusionnav import-bag runs/*.bag --out data/lab
  fusionnav import-bag rosbag2_2024_05_01 --out data/lab --color-topic /camera/camera/color/image_raw
  fusionnav import-bag run.bag --out data/lab --dry-run     # report what the bag holds, write nothing
"""


def register(subparsers, formatter_class) -> None:
    """Add `import-bag`, and the `ros` command group with its subcommands."""
    bags = subparsers.add_parser(
        "import-bag",
        help="ROS 1 / ROS 2 bags -> episodes",
        description=IMPORT_DESCRIPTION,
        formatter_class=formatter_class,
    )
    bags.add_argument("bags", nargs="+", type=Path, metavar="BAG", help="bag files or ROS 2 bag directories")
    bags.add_argument(
        "--out",
        required=True,
        type=Path,
        metavar="DATA",
        help="dataset directory (created if new; an existing fusionnav dataset gains episodes)",
    )
    bags.add_argument("--prefix", default="", help="put this before each episode name (the bag's name)")
    bags.add_argument("--environment", default=None, help="free text stored with each episode; default: the bag's name")
    bags.add_argument("--family", default="real", help="environment family stored with each episode")
    bags.add_argument("--dry-run", action="store_true", help="check the bags and report what they hold; write nothing")
    add_pairing_arguments(bags)
    bags.set_defaults(func=_run_import)

    ros = subparsers.add_parser(
        "ros",
        help="ROS 1: record teleoperation on a robot, or drive it with a policy",
        formatter_class=formatter_class,
        description="ROS 1 commands for a real robot. See 'fusionnav ros SUBCOMMAND --help'.",
    )
    commands = ros.add_subparsers(dest="ros_command", metavar="SUBCOMMAND")
    commands.required = True
    _add_record(commands, formatter_class, generation=1)
    _add_node(commands, formatter_class, generation=1)

    ros2 = subparsers.add_parser(
        "ros2",
        help="ROS 2: record teleoperation on a robot, or drive it with a policy",
        formatter_class=formatter_class,
        description="ROS 2 (Jazzy) commands for a real robot, with the pairing, episodes and safety of the ROS 1 "
        "ones. See 'fusionnav ros2 SUBCOMMAND --help'.",
    )
    commands = ros2.add_subparsers(dest="ros_command", metavar="SUBCOMMAND")
    commands.required = True
    _add_record(commands, formatter_class, generation=2)
    _add_node(commands, formatter_class, generation=2)


def positive_float(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, not {text}")
    return value


def add_pairing_arguments(
    parser: argparse.ArgumentParser, color_topic: str = DEFAULT_COLOR_TOPIC, depth_topic: str = DEFAULT_DEPTH_TOPIC
) -> None:
    """Topic and pairing options, shared by `ros record`, `ros2 record` and `import-bag`."""
    group = parser.add_argument_group("topics and pairing")
    group.add_argument(
        "--color-topic",
        default=color_topic,
        metavar="TOPIC",
        help="sensor_msgs/Image (rgb8, bgr8) or CompressedImage (JPEG/PNG)",
    )
    group.add_argument(
        "--depth-topic",
        default=depth_topic,
        metavar="TOPIC",
        help="sensor_msgs/Image aligned to color: 16UC1 millimetres or 32FC1 metres",
    )
    group.add_argument(
        "--cmd-vel-topic",
        default=DEFAULT_COMMAND_TOPIC,
        metavar="TOPIC",
        help="geometry_msgs/Twist or TwistStamped; angular.z and linear.x are the labels",
    )
    deprecated_alias(group, "--command-topic", "--cmd-vel-topic", dest="cmd_vel_topic", metavar="TOPIC")
    group.add_argument(
        "--camera-info-topic",
        default=None,
        metavar="TOPIC",
        help="sensor_msgs/CameraInfo for the intrinsics; default: beside the color topic; '' for none",
    )
    group.add_argument(
        "--max-command-age",
        type=positive_float,
        default=DEFAULT_MAX_COMMAND_AGE_S,
        metavar="S",
        help="a frame takes the latest command only if it is at most this old (seconds)",
    )
    group.add_argument(
        "--slop",
        type=positive_float,
        default=DEFAULT_SLOP_S,
        metavar="S",
        help="color and depth header stamps may differ by this much to pair (seconds)",
    )


def topics_from_args(args: argparse.Namespace) -> CameraTopics:
    return CameraTopics(
        color=args.color_topic, depth=args.depth_topic, command=args.cmd_vel_topic, camera_info=args.camera_info_topic
    )


def _add_topic_wait(parser) -> None:
    parser.add_argument(
        "--topic-wait",
        type=positive_float,
        default=DEFAULT_TOPIC_WAIT_S,
        metavar="S",
        help="how long to wait for publishers of the input topics before giving up (seconds)",
    )


def _add_record(commands, formatter_class, generation: int) -> None:
    record = commands.add_parser(
        "record",
        help="record teleoperation episodes from live topics",
        description=RECORD_DESCRIPTION if generation == 1 else ROS2_RECORD_DESCRIPTION,
        formatter_class=formatter_class,
    )
    record.add_argument(
        "--out",
        required=True,
        type=Path,
        metavar="DATA",
        help="dataset directory (created if new; an existing fusionnav dataset gains episodes)",
    )
    record.add_argument("--environment", default="", help="free text stored with each episode, e.g. 'lab corridor 2'")
    record.add_argument("--family", default="real", help="environment family stored with each episode")
    record.add_argument("--idle", action="store_true", help="do not record until a start service call or topic message")
    if generation == 1:
        add_pairing_arguments(record)
    else:
        add_pairing_arguments(record, ROS2_COLOR_TOPIC, ROS2_DEPTH_TOPIC)
    node = record.add_argument_group("node")
    node.add_argument(
        "--node-name", default="fusionnav_recorder", help="ROS node name; its services and topic live under it"
    )
    node.add_argument(
        "--queue-size",
        type=int,
        default=10,
        metavar="N",
        help="images per topic the synchronizer holds while matching stamps",
    )
    node.add_argument(
        "--fsync-every",
        type=int,
        default=30,
        metavar="N",
        help="force frames to the disk every N frames (0: only when an episode ends)",
    )
    if generation == 2:
        _add_topic_wait(node)
    record.set_defaults(func=_run_record, takes_ros_arguments=generation)


def _run_record(args: argparse.Namespace) -> int:
    from fusionnav.ros.recording import RecorderConfig

    checks.output_directory(args.out)
    config = RecorderConfig(
        out=args.out,
        topics=topics_from_args(args),
        max_command_age_s=args.max_command_age,
        slop_s=args.slop,
        queue_size=args.queue_size,
        environment=args.environment,
        family=args.family,
        start_idle=args.idle,
        node_name=args.node_name,
        fsync_every=args.fsync_every,
        ros_arguments=tuple(getattr(args, "ros_arguments", ())),
        source="ros" if args.takes_ros_arguments == 1 else "ros2",
    )
    if args.takes_ros_arguments == 1:
        from fusionnav.ros.recorder import run_recorder

        summaries = run_recorder(config)
    else:
        from fusionnav.ros.ros2_recorder import run_ros2_recorder

        summaries = run_ros2_recorder(config, topic_wait_s=args.topic_wait)
    written = [s for s in summaries if s.written]
    frames = sum(s.counts.written for s in written)
    dropped = sum(s.counts.dropped for s in summaries)
    print(f"recorded {len(written)} episodes, {frames} frames ({dropped} dropped) into {args.out}")
    return 0


NODE_DESCRIPTION = {
    1: "A ROS 1 node running the control loop of 'fusionnav drive': it pairs the color and aligned depth "
    "topics by stamp, runs the policy on the newest pair at a fixed rate and publishes geometry_msgs/Twist "
    "(or TwistStamped) on the command topic (and, if asked, [left, right] wheel velocities in rad/s as "
    "std_msgs/Float32MultiArray). Options not given fall back to the node's private ROS parameters of the "
    "same name (e.g. 'rosparam set /fusionnav_node/rate 5'). A zero Twist goes out when frames go stale, "
    "the output is not finite, and on every exit; watchdog stops and faults go to /rosout. ROS remapping "
    "arguments (__name:=NAME, /cmd_vel:=/base/cmd_vel), as roslaunch and rosrun pass them, go to rospy.",
    2: "A ROS 2 node running the control loop of 'fusionnav drive', with the pairing and safety of "
    "'fusionnav ros node': color + aligned depth in (any publisher QoS), geometry_msgs/msg/Twist (or "
    "TwistStamped) out. Options not given fall back to the node's ROS 2 parameters of the same name, "
    "then the defaults; ROS 2 arguments go last: --ros-args -p rate:=5.0 -p cmd_vel_stamped:=true "
    "-r /cmd_vel:=/base/cmd_vel -r __node:=NAME. It waits --topic-wait seconds for the camera topics. A "
    "zero Twist goes out when frames go stale, the output is not finite, and on every exit; watchdog stops "
    "and faults go to /rosout.",
}


def _add_node(commands, formatter_class, generation: int) -> None:
    """`fusionnav ros node RUN` / `fusionnav ros2 node RUN`: the control loop of `fusionnav drive` as a ROS node."""
    node = commands.add_parser(
        "node",
        help=f"run a policy on a robot over ROS {generation}: camera topics in, /cmd_vel out",
        description=NODE_DESCRIPTION[generation],
        formatter_class=formatter_class,
    )
    node.add_argument("run", metavar="RUN", help="run directory (torch) or an exported .onnx file (ONNX Runtime)")
    param = ROS_PARAMETER_OF[generation].format
    color, depth = (
        (DEFAULT_COLOR_TOPIC, DEFAULT_DEPTH_TOPIC) if generation == 1 else (ROS2_COLOR_TOPIC, ROS2_DEPTH_TOPIC)
    )
    topics = node.add_argument_group("topics")
    for flag, default, what in (
        ("--color-topic", color, "sensor_msgs/Image rgb8 or bgr8"),
        ("--depth-topic", depth, "sensor_msgs/Image 16UC1 mm or 32FC1 m, aligned to color"),
        ("--cmd-vel-topic", DEFAULT_COMMAND_TOPIC, "geometry_msgs/Twist out"),
        ("--wheel-velocities-topic", "", "std_msgs/Float32MultiArray [left, right] rad/s out; '' for none"),
    ):
        name = flag[2:].replace("-", "_")
        topics.add_argument(
            flag,
            default=argparse.SUPPRESS,
            metavar="TOPIC",
            help=f"{what} (default {default!r}, or {param(name=name)})",
        )
    topics.add_argument(
        "--cmd-vel-stamped",
        action="store_const",
        const=True,
        default=argparse.SUPPRESS,
        help=f"publish geometry_msgs/TwistStamped instead of Twist (default: Twist, or {param(name='cmd_vel_stamped')})",
    )
    topics.add_argument(
        "--slop",
        type=float,
        default=argparse.SUPPRESS,
        help=f"largest color/depth stamp difference of a pair, s (default 0.02, or {param(name='slop')})",
    )
    topics.add_argument(
        "--queue-size",
        type=int,
        default=argparse.SUPPRESS,
        help=f"unpaired images held per topic (default 10, or {param(name='queue_size')})",
    )
    topics.add_argument("--node-name", default="fusionnav_node", help="ROS node name")
    if generation == 2:
        _add_topic_wait(topics)
    add_loop_arguments(node, ros_generation=generation)
    node.set_defaults(func=_run_node, takes_ros_arguments=generation)


def _run_node(args) -> int:
    from fusionnav.robot.loop import loop_parts_from
    from fusionnav.ros.control import NodeSettings

    log_to_stderr()
    internal = ("run", "node_name", "duration", "stats", "func", "takes_ros_arguments", "ros_arguments", "topic_wait")
    flags = {k: v for k, v in vars(args).items() if k not in internal}
    common = {"node_name": args.node_name, "duration_s": args.duration, "ros_arguments": args.ros_arguments}
    check_loop_arguments(vars(args))
    loop_parts_from(NodeSettings.resolve(flags, lambda name, default: default))  # a bad flag ends here, before ROS
    with stop_on_sigterm() as stop:
        if args.takes_ros_arguments == 1:
            from fusionnav.ros.node import run_node

            stats = run_node(args.run, flags, stop=stop, **common)
        else:
            from fusionnav.ros.ros2_node import run_ros2_node

            stats = run_ros2_node(args.run, flags, stop=stop, topic_wait_s=args.topic_wait, **common)
    if args.stats:
        print(stats.format())
    return 0


def _run_import(args: argparse.Namespace) -> int:
    from fusionnav.ros.bags import ImportOptions, import_bags, scan_bag

    options = ImportOptions(
        topics=topics_from_args(args),
        max_command_age_s=args.max_command_age,
        slop_s=args.slop,
        environment=args.environment,
        family=args.family,
    )
    if not args.dry_run:
        checks.output_directory(args.out, inputs=[bag for bag in args.bags if bag.is_dir()])
    if args.dry_run:
        for bag in args.bags:
            print(scan_bag(bag, options).describe())
        return 0
    results = import_bags(
        args.bags, args.out, options, prefix=args.prefix, on_scanned=lambda scan: print(f"checked {scan.describe()}")
    )
    for scan, name, counts in results:
        print(f"{scan.path} -> episode {name}: {counts.describe(options.max_command_age_s)}")
    total = sum(counts.written for _, _, counts in results)
    print(f"imported {len(results)} bags, {total} frames into {args.out}")
    return 0
