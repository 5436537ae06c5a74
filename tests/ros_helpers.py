"""Test helpers for the ROS side: synthetic RGB-D frames, bags written with rosbags, a real
roscore on 127.0.0.1, and a publisher process that plays a teleoperated camera.

Frame `i` carries its index in its pixels, so a test can check that every recorded label
belongs to the image it is stored with:

- color: the top-left 16x16 block has R = 8 * (i % 32), G = 8 * (i // 32) (survives JPEG);
- depth: pixel (0, 0) is 1000 + i millimetres (exact in 16UC1 and 32FC1);
- command `j` (sent just before frame `j`) has angular.z = 0.01 * j and linear.x = 0.1.

Run as a script, this file is the publisher: `python tests/ros_helpers.py publish --rate 10 ...`.
It also reads control lines on stdin: `start` / `stop` call the recorder's services,
`topic true|false` publishes on its control topic, `quit` exits; each answers one line on stdout.
"""

from __future__ import annotations

import contextlib
import os
import shlex
import signal
import socket
import subprocess
import sys
import time
import xmlrpc.client
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
INDEX_BLOCK = 16

PUBLISHER_NEEDS = ("rospy", "sensor_msgs.msg", "geometry_msgs.msg", "std_msgs.msg")  # std_srvs.srv for start/stop
NODE_NEEDS = ("rospy", "rosgraph", "sensor_msgs.msg", "geometry_msgs.msg", "std_msgs.msg")
RECORDER_NEEDS = (*NODE_NEEDS, "std_srvs.srv")


def skip_unless_ros_imports(*modules: str) -> None:
    """Skip the calling test module unless each of ROS 1's Python `modules` imports (each is one Debian
    package: std_srvs.srv is python3-std-srvs), so a missing optional part is a skip, never a failure."""
    import pytest

    from fusionnav.ros.env import ensure_ros_on_path

    ensure_ros_on_path()
    for module in modules:
        package = "python3-" + module.split(".")[0].replace("_", "-")
        pytest.importorskip(module, reason=f"needs ROS 1's {module} (apt-get install {package})", exc_type=ImportError)


# ---------------------------------------------------------------- synthetic frames


def synthetic_frame(index: int, height: int = 48, width: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """A corridor-like RGB-D frame: (H, W, 3) uint8 RGB and (H, W) uint16 mm, index encoded."""
    rows = np.linspace(0.0, 1.0, height)[:, None]
    cols = np.linspace(0.0, 1.0, width)[None, :]
    wall = rows < 0.45
    rgb = np.empty((height, width, 3), dtype=np.uint8)
    rgb[..., 0] = np.where(wall, 170, 90 + 60 * rows)
    rgb[..., 1] = np.where(wall, 180, 80 + 50 * rows)
    rgb[..., 2] = np.where(wall, 200, 60 + 30 * rows)
    depth_m = np.where(wall, 4.0, 0.45 / np.maximum(rows - 0.35, 0.05)) + 0 * cols
    box_left = int((0.15 + 0.6 * ((index * 0.05) % 1.0)) * width)
    box = (slice(int(0.3 * height), int(0.8 * height)), slice(box_left, min(box_left + width // 5, width)))
    rgb[box] = (200, 60, 40)
    depth_m[box] = 1.2
    depth_mm = np.clip(depth_m * 1000, 0, 10000).astype(np.uint16)
    depth_mm[-3:, :4] = 0  # a hole: invalid depth
    rgb[:INDEX_BLOCK, :INDEX_BLOCK] = (8 * (index % 32), 8 * (index // 32 % 32), 0)
    depth_mm[0, 0] = 1000 + index
    return rgb, depth_mm


def index_from_color(rgb: np.ndarray) -> int:
    block = rgb[:INDEX_BLOCK, :INDEX_BLOCK].reshape(-1, 3).mean(axis=0)
    return int(round(block[0] / 8)) + 32 * int(round(block[1] / 8))


def index_from_depth(depth_mm: np.ndarray) -> int:
    return int(depth_mm[0, 0]) - 1000


def command_for(index: int) -> tuple[float, float]:
    """(angular rad/s, linear m/s) of command `index`."""
    return round(0.01 * index, 6), 0.1


def jpeg_bytes(rgb: np.ndarray) -> bytes:
    import io

    from PIL import Image

    out = io.BytesIO()
    Image.fromarray(rgb).save(out, format="JPEG", quality=95)
    return out.getvalue()


# ---------------------------------------------------------------- bags written with rosbags


def write_bag(
    path: Path,
    kind: str = "ros1",
    frames: int = 20,
    rate_hz: float = 10.0,
    color_encoding: str = "rgb8",
    depth_encoding: str = "16UC1",
    compressed_color: bool = False,
    size: tuple[int, int] = (48, 64),
    commands: bool | range = True,
    camera_info: bool = True,
    topics: dict | None = None,
    command_type: str = "geometry_msgs/msg/Twist",
    depth_size: tuple[int, int] | None = None,
    depth_delay_s: float = 0.0,
    garbage_color: tuple = (),
    short_depth: tuple = (),
    start_s: float = 1_700_000_000.0,
) -> Path:
    """Write a bag of `frames` synthetic frames with rosbags; `kind` is ros1, sqlite3 or mcap.

    Command j is written 10 ms before frame j, for j in `commands` (True: every frame).
    Frames in `garbage_color` get color bytes that do not deserialize, those in `short_depth`
    depth images with too little data; depth stamps lag color by `depth_delay_s`.
    """
    from rosbags.typesys import Stores, get_typestore

    from fusionnav.ros.images import color_image_fields, depth_image_fields

    topics = {
        "color": "/camera/color/image_raw",
        "depth": "/camera/aligned_depth_to_color/image_raw",
        "command": "/cmd_vel",
        "camera_info": "/camera/color/camera_info",
        **(topics or {}),
    }
    ros1 = kind == "ros1"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    types = store.types
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    height, width = size
    command_frames = range(frames) if commands is True else (commands or range(0))

    def header(t: float):
        stamp = types["builtin_interfaces/msg/Time"](sec=int(t), nanosec=int(round((t % 1) * 1e9)) % 1_000_000_000)
        if ros1:
            return types["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id="camera_color_optical_frame")
        return types["std_msgs/msg/Header"](stamp=stamp, frame_id="camera_color_optical_frame")

    def image(t: float, fields: dict):
        data = np.frombuffer(fields["data"], np.uint8)
        return types["sensor_msgs/msg/Image"](header=header(t), **{**fields, "data": data})

    def info(t: float):
        k = np.array([50.0, 0, (width - 1) / 2, 0, 50.0, (height - 1) / 2, 0, 0, 1])
        roi = types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        names = ("D", "K", "R", "P") if ros1 else ("d", "k", "r", "p")
        arrays = dict(zip(names, (np.zeros(5), k, np.eye(3).ravel(), np.zeros(12)), strict=True))
        return types["sensor_msgs/msg/CameraInfo"](
            header=header(t),
            height=height,
            width=width,
            distortion_model="plumb_bob",
            binning_x=0,
            binning_y=0,
            roi=roi,
            **arrays,
        )

    def twist(t: float, j: int):
        vector = types["geometry_msgs/msg/Vector3"]
        angular, linear = command_for(j)
        msg = types["geometry_msgs/msg/Twist"](
            linear=vector(x=linear, y=0.0, z=0.0), angular=vector(x=0.0, y=0.0, z=angular)
        )
        if command_type.endswith("TwistStamped"):
            return types["geometry_msgs/msg/TwistStamped"](header=header(t), twist=msg)
        return msg

    color_type = "sensor_msgs/msg/CompressedImage" if compressed_color else "sensor_msgs/msg/Image"
    writer = _bag_writer(path, kind)
    with writer:
        conn = {
            "color": writer.add_connection(topics["color"], color_type, typestore=store),
            "depth": writer.add_connection(topics["depth"], "sensor_msgs/msg/Image", typestore=store),
        }
        if command_frames:
            conn["command"] = writer.add_connection(topics["command"], command_type, typestore=store)
        if camera_info:
            conn["camera_info"] = writer.add_connection(
                topics["camera_info"], "sensor_msgs/msg/CameraInfo", typestore=store
            )

        def put(role, msg, at, garbage=False):
            raw = b"\x07garbage" if garbage else serialize(msg, msg.__msgtype__)
            writer.write(conn[role], int(round(at * 1e9)), raw)

        for j in range(frames):
            t = start_s + j / rate_hz
            if j in command_frames:
                put("command", twist(t - 0.01, j), t - 0.01)
            rgb, depth_mm = synthetic_frame(j, height, width)
            if compressed_color:
                color_msg = types["sensor_msgs/msg/CompressedImage"](
                    header=header(t), format="rgb8; jpeg compressed bgr8", data=np.frombuffer(jpeg_bytes(rgb), np.uint8)
                )
            else:
                color_msg = image(t, color_image_fields(rgb, color_encoding))
            if depth_size:
                depth_mm = np.zeros(depth_size, np.uint16) + depth_mm[0, 0]
            depth_fields = depth_image_fields(depth_mm, depth_encoding)
            if j in short_depth:
                depth_fields["data"] = depth_fields["data"][:-2]
            put("color", color_msg, t + 0.002, garbage=j in garbage_color)
            put("depth", image(t + depth_delay_s, depth_fields), t + 0.003)
            if camera_info:
                put("camera_info", info(t), t + 0.004)
    return path


def _bag_writer(path: Path, kind: str):
    if kind == "ros1":
        from rosbags.rosbag1 import Writer

        return Writer(path)
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[kind]
    return Writer(path, version=9, storage_plugin=plugin)


# ---------------------------------------------------------------- roscore and ROS processes


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def ros_env(master_port: int, ros_home: Path) -> dict:
    env = dict(os.environ)
    env.update(
        ROS_MASTER_URI=f"http://127.0.0.1:{master_port}",
        ROS_IP="127.0.0.1",
        ROS_HOME=str(ros_home),
        PYTHONUNBUFFERED="1",
    )
    env.pop("ROS_HOSTNAME", None)
    return env


def stop_process(proc: subprocess.Popen, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> int:
    """Signal one process we started (by its PID), wait for it, SIGKILL it if it lingers."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    return proc.returncode


@contextlib.contextmanager
def running_roscore(ros_home: Path):
    """A real roscore on 127.0.0.1 at a free port; yields its environment for child processes."""
    ros_home.mkdir(parents=True, exist_ok=True)
    port = free_port()
    env = ros_env(port, ros_home)
    log = open(ros_home / "roscore.log", "wb")
    proc = subprocess.Popen(
        ["roscore", "-p", str(port)],
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        master = xmlrpc.client.ServerProxy(env["ROS_MASTER_URI"])
        deadline = time.monotonic() + 30
        while True:
            try:
                master.getPid("/test")
                break
            except OSError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    log_tail = (ros_home / "roscore.log").read_text()[-2000:]
                    raise RuntimeError(f"roscore did not start: {log_tail}") from None
                time.sleep(0.1)
        yield env
    finally:
        stop_process(proc)  # roslaunch ends rosmaster and rosout on SIGTERM
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)  # the group we made for it, should anything linger
        log.close()


def wait_for(predicate, timeout_s: float, what: str, interval_s: float = 0.05):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def frames_on_disk(episode_dir: Path) -> int:
    """Committed frame rows of an episode being written (header excluded)."""
    path = episode_dir / "frames.csv"
    return max(path.read_text().count("\n") - 1, 0) if path.exists() else 0


class Publisher:
    """The publisher script in its own process, with its stdin control channel."""

    def __init__(self, env: dict, log_path: Path, *args: str):
        self._log = open(log_path, "wb")
        self.proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), "publish", *args],
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._log,
            text=True,
        )
        assert self.request("ping") == "pong"

    def request(self, line: str) -> str:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        answer = self.proc.stdout.readline().strip()
        if not answer:
            raise AssertionError(f"publisher gave no answer to {line!r} (exit {self.proc.poll()})")
        return answer

    def close(self) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(BrokenPipeError, OSError):
                self.proc.stdin.write("quit\n")
                self.proc.stdin.flush()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                stop_process(self.proc)
        self._log.close()


def _publish_main(argv: list[str]) -> None:
    import argparse
    import threading

    from fusionnav.ros.env import import_ros
    from fusionnav.ros.images import color_image_fields, depth_image_fields

    parser = argparse.ArgumentParser()
    parser.add_argument("--rate", type=float, default=10.0)
    parser.add_argument("--color-encoding", default="rgb8")
    parser.add_argument("--depth-encoding", default="16UC1")
    parser.add_argument("--command-gap", default="", help="A:B:P - no command for frames with A <= i % P < B")
    parser.add_argument("--cmd-vel-topic", default="/cmd_vel")
    parser.add_argument("--recorder", default="/fusionnav_recorder")
    args = parser.parse_args(argv)

    rospy = import_ros("rospy")
    sensor_msgs = import_ros("sensor_msgs.msg")
    geometry_msgs = import_ros("geometry_msgs.msg")
    std_msgs = import_ros("std_msgs.msg")
    rospy.init_node("fake_camera", disable_signals=True)
    color_pub = rospy.Publisher("/camera/color/image_raw", sensor_msgs.Image, queue_size=10, tcp_nodelay=True)
    depth_pub = rospy.Publisher(
        "/camera/aligned_depth_to_color/image_raw", sensor_msgs.Image, queue_size=10, tcp_nodelay=True
    )
    info_pub = rospy.Publisher("/camera/color/camera_info", sensor_msgs.CameraInfo, queue_size=10)
    cmd_pub = rospy.Publisher(args.cmd_vel_topic, geometry_msgs.Twist, queue_size=10, tcp_nodelay=True)
    control_pub = rospy.Publisher(f"{args.recorder}/recording", std_msgs.Bool, queue_size=1, latch=True)
    gap = [int(x) for x in args.command_gap.split(":")] if args.command_gap else None
    stop = threading.Event()

    def loop():
        index = 0
        period = 1.0 / args.rate
        next_at = time.monotonic()
        while not stop.is_set() and not rospy.is_shutdown():
            if not gap or not (gap[0] <= index % gap[2] < gap[1]):
                angular, linear = command_for(index)
                cmd = geometry_msgs.Twist()
                cmd.angular.z, cmd.linear.x = angular, linear
                cmd_pub.publish(cmd)
            time.sleep(0.02)  # the command reaches the recorder before the frame it labels
            rgb, depth_mm = synthetic_frame(index)
            stamp = rospy.Time.now()
            color = sensor_msgs.Image(**color_image_fields(rgb, args.color_encoding))
            depth = sensor_msgs.Image(**depth_image_fields(depth_mm, args.depth_encoding))
            info = sensor_msgs.CameraInfo(height=48, width=64, K=[50.0, 0, 31.5, 0, 50.0, 23.5, 0, 0, 1])
            for msg in (color, depth, info):
                msg.header.stamp = stamp
            color_pub.publish(color)
            depth_pub.publish(depth)
            info_pub.publish(info)
            index += 1
            # a late frame is not made up for with a burst, as a camera drops frames: frames published back to back
            # would have stamps within the pairing slop, and a node could pair one's color with the next one's depth
            next_at = max(next_at + period, time.monotonic() + 0.5 * period)
            time.sleep(max(next_at - time.monotonic(), 0.0))

    threading.Thread(target=loop, daemon=True).start()
    for line in sys.stdin:
        words = line.split()
        if not words:
            continue
        if words[0] == "quit":
            break
        if words[0] == "ping":
            answer = "pong"
        elif words[0] in ("start", "stop"):
            try:
                service = f"{args.recorder}/{words[0]}"
                rospy.wait_for_service(service, timeout=10)
                reply = rospy.ServiceProxy(service, import_ros("std_srvs.srv").Trigger)()
                answer = f"{reply.success} {reply.message}"
            except Exception as err:  # report, keep serving
                answer = f"error {err}"
        elif words[0] == "topic":
            control_pub.publish(std_msgs.Bool(data=words[1] == "true"))
            answer = "sent"
        else:
            answer = f"unknown {words[0]}"
        print(answer.replace("\n", " "), flush=True)
    stop.set()
    rospy.signal_shutdown("quit")


# ---------------------------------------------------------------- the fusionnav CLI in a process

# Our commands only, so that another area's import problems cannot break these tests.
OUR_COMMANDS = ["fusionnav.data.cli", "fusionnav.ros.cli"]
CLI = [
    sys.executable,
    "-c",
    f"import sys, fusionnav.cli as cli; cli.COMMAND_MODULES = {OUR_COMMANDS!r}; sys.exit(cli.main())",
]


def cli_main(*args: str) -> int:
    """`fusionnav ARGS...` in this process (exit status returned; output to the captured stdout/stderr)."""
    import fusionnav.cli as cli

    modules = cli.COMMAND_MODULES
    cli.COMMAND_MODULES = OUR_COMMANDS
    try:
        return cli.main([str(a) for a in args])
    except SystemExit as exit_:  # argparse: --help, usage errors
        return int(exit_.code or 0)
    finally:
        cli.COMMAND_MODULES = modules


def roslaunch_env(ros: dict, tmp_path: Path) -> dict:
    """`ros` with ros1/ on ROS_PACKAGE_PATH and, first on PATH, a `fusionnav` running this checkout (the package's
    scripts run `fusionnav` from the PATH), so `roslaunch ros1/launch/FILE.launch` starts our nodes."""
    shim = tmp_path / "bin" / "fusionnav"
    shim.parent.mkdir(exist_ok=True)
    shim.write_text(f'#!/bin/sh\nexec {shlex.join(CLI)} "$@"\n')
    shim.chmod(0o755)
    return {**ros, "PATH": f"{shim.parent}:{ros['PATH']}", "ROS_PACKAGE_PATH": str(REPO / "ros1")}


class CliProcess:
    """`fusionnav ARGS...` running in the background, its output going to a log file."""

    def __init__(self, env: dict, log_path: Path, *args: str):
        self.log_path = log_path
        self._log = open(log_path, "wb")
        self.proc = subprocess.Popen(
            [*CLI, *args], env=env, stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL
        )

    def output(self) -> str:
        return self.log_path.read_text()

    def wait_for_output(self, text: str, timeout_s: float = 20.0, count: int = 1) -> str:
        def seen():
            if self.proc.poll() is not None and self.output().count(text) < count:
                raise AssertionError(
                    f"fusionnav exited with {self.proc.returncode} before printing {text!r}:\n{self.output()}"
                )
            return self.output().count(text) >= count

        wait_for(seen, timeout_s, f"{text!r} in the output of fusionnav")
        return self.output()

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = 15.0) -> int:
        code = stop_process(self.proc, sig, timeout_s)
        self._log.close()
        return code


if __name__ == "__main__":
    if sys.argv[1:2] == ["publish"]:
        _publish_main(sys.argv[2:])
