"""`fusionnav drive` (the policy on a robot without ROS) and the options it shares with `fusionnav ros node`."""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import sys
import threading

from fusionnav import checks
from fusionnav.cli_options import add_camera_hw, deprecated_alias
from fusionnav.modalities import MODALITIES
from fusionnav.robot.spec import PAPER_ROBOT

EMULATOR_PORT = "emulator"


def register(subparsers, formatter_class) -> None:
    drive = subparsers.add_parser(
        "drive",
        help="run a policy on the robot directly: RealSense camera (or a replay) -> Arduino base",
        description="Run a trained policy in a fixed-rate control loop: newest color + depth pair -> policy -> "
        "clamped angular velocity -> wheel velocities (Eq. 9) -> the Arduino base in firmware/ over "
        "serial. A watchdog stops the base when frames are stale, the output is not finite or the base "
        "stops answering. Ctrl-C or SIGTERM stops the base and exits.",
        formatter_class=formatter_class,
    )
    drive.add_argument("run", metavar="RUN", help="run directory (torch) or an exported .onnx file (ONNX Runtime)")
    source = drive.add_argument_group("frame source")
    source.add_argument("--replay", metavar="DATA", help="replay the episodes of a dataset instead of the camera")
    source.add_argument("--episode", help="with --replay: only this episode")
    source.add_argument("--speed", type=float, default=1.0, help="with --replay: playback speed factor")
    add_camera_hw(
        source,
        default=(360, 640),
        help_text="RealSense color and depth resolution (a whole multiple of the net's input is fastest)",
    )
    deprecated_alias(source, "--camera-size", "--camera-hw H W", dest="camera_hw", type=_size, metavar="HxW")
    source.add_argument("--fps", type=int, default=30, help="RealSense frame rate")
    source.add_argument(
        "--camera-serial", metavar="SERIAL", help="serial number of the RealSense to use; none: the first one found"
    )
    base = drive.add_argument_group("base")
    base.add_argument(
        "--port",
        default="/dev/ttyACM0",
        help=f"serial port of the Arduino base, or '{EMULATOR_PORT}' for a simulated one on a pty",
    )
    base.add_argument(
        "--ack-timeout", type=float, default=0.05, metavar="S", help="seconds to wait for the base's acknowledgement"
    )
    add_loop_arguments(drive)
    drive.set_defaults(func=run_drive)


LOOP_DEFAULTS = {
    "rate": PAPER_ROBOT.control_hz,
    "linear_velocity": PAPER_ROBOT.linear_velocity_mps,
    "max_angular_velocity": PAPER_ROBOT.max_angular_velocity_radps,
    "frame_timeout": PAPER_ROBOT.frame_timeout_s,
    "wheel_radius": PAPER_ROBOT.wheel_radius_m,
    "half_track": PAPER_ROBOT.half_track_m,
}


# how each ROS generation's help names the node parameter an option falls back to
ROS_PARAMETER_OF = {
    1: "the ROS param ~{name}",  # private: rosparam set /fusionnav_node/{name} VALUE
    2: "the ROS 2 parameter -p {name}:=VALUE",  # given after --ros-args
}


def add_loop_arguments(parser, ros_generation: int | None = None) -> None:
    """The control-loop options `drive`, `ros node` and `ros2 node` share; for a node (`ros_generation` 1 or 2)
    an option not given falls back to the node's ROS parameter of the same name (`--max-angular-velocity` ->
    `~max_angular_velocity` in ROS 1, `max_angular_velocity` in ROS 2)."""
    group = parser.add_argument_group("control loop")

    def option(flag, help_text, **kwargs):
        name = flag[2:].replace("-", "_")
        if name in LOOP_DEFAULTS:
            if ros_generation:
                kwargs["default"] = argparse.SUPPRESS
                parameter = ROS_PARAMETER_OF[ros_generation].format(name=name)
                help_text += f" (default {LOOP_DEFAULTS[name]:g}, or {parameter})"
            else:
                kwargs["default"] = LOOP_DEFAULTS[name]
        group.add_argument(flag, help=help_text, **kwargs)

    option(
        "--modality",
        "zero an input at run time (sensor-failure test); none: the run's own",
        choices=MODALITIES,
    )
    option("--rate", "control rate, Hz", type=float)
    option("--linear-velocity", "fixed forward speed, m/s", type=float)
    option("--max-angular-velocity", "angular velocity bound, rad/s", type=float)
    option("--frame-timeout", "frames older than this stop the base, s", type=float)
    option("--wheel-radius", "wheel radius R, m", type=float)
    option("--half-track", "half the wheel track L, m", type=float)
    option(
        "--onnx-providers",
        "with an .onnx file: ONNX Runtime execution providers, comma-separated, in order of "
        "preference, e.g. TensorrtExecutionProvider,CUDAExecutionProvider,CPUExecutionProvider on a Jetson "
        "(default: CPUExecutionProvider)",
        metavar="P1,P2",
    )
    option("--duration", "stop after this many seconds; none: run until stopped", type=float)
    option("--stats", "print frame->command latency p50/p99 and missed deadlines at the end", action="store_true")


# what each control-loop option may be: (low, high, low excluded)
LOOP_LIMITS = {
    "rate": (0, 100, True),
    "linear_velocity": (0, 2, False),
    "max_angular_velocity": (0, 10, False),
    "frame_timeout": (0, 60, True),
    "wheel_radius": (0, 1, True),
    "half_track": (0, 2, True),
    "duration": (0, None, True),
}


def check_loop_arguments(settings: dict) -> None:
    """UserError naming the first control-loop option (flag or ROS parameter) that is not a number in its range;
    options not given (None, or absent) are skipped."""
    for name, (low, high, low_open) in LOOP_LIMITS.items():
        if settings.get(name) is not None:
            checks.number(settings[name], f"--{name.replace('_', '-')}", low=low, high=high, low_open=low_open)


class _StderrHandler(logging.StreamHandler):
    """Writes to whatever sys.stderr is at the time (rospy and test harnesses swap it)."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, _value):
        pass


def log_to_stderr() -> None:
    """Show the runtime's log lines (watchdog stops and resumes) on stderr, once per process.

    Only fusionnav's logger gets the handler: rospy's chatter stays in its own log files.
    """
    logger = logging.getLogger("fusionnav")
    if not any(isinstance(h, _StderrHandler) for h in logger.handlers):
        handler = _StderrHandler()
        handler.setFormatter(logging.Formatter("fusionnav: %(message)s"))
        logger.addHandler(handler)
        logger.setLevel(logging.INFO)


@contextlib.contextmanager
def stop_on_sigterm():
    """An event set by SIGTERM, so `kill PID` ends the loop like Ctrl-C does: base stopped first."""
    stop = threading.Event()
    try:
        previous = signal.signal(signal.SIGTERM, lambda signum, frame: stop.set())
    except ValueError:  # not the main thread: nothing to install
        previous = None
    try:
        yield stop
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _size(text: str) -> tuple[int, int]:
    try:
        height, width = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} must look like HEIGHTxWIDTH, e.g. 360x640") from None
    return height, width


def run_drive(args) -> int:
    from fusionnav.policy import load_policy, parse_onnx_providers
    from fusionnav.robot.loop import ControlLoop, loop_parts_from

    log_to_stderr()
    check_loop_arguments(vars(args))
    checks.number(args.speed, "--speed", low=0, low_open=True)
    checks.number(args.ack_timeout, "--ack-timeout", low=0, low_open=True)
    checks.count(args.fps, "--fps")
    checks.sizes(args.camera_hw, "--camera-hw H W", length=2)
    config, drive = loop_parts_from(args)
    policy = load_policy(args.run, args.modality, parse_onnx_providers(args.onnx_providers))
    with contextlib.ExitStack() as stack:
        source = stack.enter_context(contextlib.closing(_open_source(args)))
        port = args.port
        if port == EMULATOR_PORT:
            from fusionnav.robot.base_emulator import EmulatedBase

            port = stack.enter_context(EmulatedBase()).port
        from fusionnav.robot.serial_base import SerialBase

        base = stack.enter_context(contextlib.closing(SerialBase(port, ack_timeout_s=args.ack_timeout)))
        stop = stack.enter_context(stop_on_sigterm())
        where = f"replay of {args.replay}" if args.replay else "the RealSense camera"
        logging.getLogger("fusionnav.robot").info(
            "driving with %s (%s) from %s at %g Hz, base on %s; Ctrl-C stops",
            args.run,
            policy.modality,
            where,
            config.rate_hz,
            args.port,
        )
        stats = ControlLoop(source, policy, base, drive, config).run(duration_s=args.duration, stop=stop)
    if args.stats:
        print(stats.format())
    return 0


def _open_source(args):
    if args.replay:
        from fusionnav.robot.frames import ReplayFrameSource

        return ReplayFrameSource(args.replay, episode=args.episode, speed=args.speed)
    from fusionnav.robot.realsense import RealSenseSource

    height, width = args.camera_hw
    return RealSenseSource(width=width, height=height, fps=args.fps, serial_number=args.camera_serial)
