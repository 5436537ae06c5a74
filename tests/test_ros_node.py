"""`fusionnav ros node` against a real roscore: a camera process publishes Image messages, a listener
process records what the node publishes, and the node runs in a third process.

Run as a script this file is that listener (`listen OUT`: every Twist on /cmd_vel, every wheel
velocity message and every /rosout_agg line, one line each) or a camera with a bad encoding (`publish-bad`).
"""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import time
import xmlrpc.client
from pathlib import Path

import numpy as np
import pytest

from ros_helpers import (
    CLI,
    NODE_NEEDS,
    REPO,
    Publisher,
    free_port,
    ros_env,
    roslaunch_env,
    running_roscore,
    skip_unless_ros_imports,
    stop_process,
    synthetic_frame,
    wait_for,
)

pytestmark = pytest.mark.skipif(shutil.which("roscore") is None, reason="needs Debian's ROS 1 (roscore)")
skip_unless_ros_imports(*NODE_NEEDS)

NODE = [*CLI, "ros", "node"]  # `fusionnav ros node`, with only the data and ros commands loaded
FRAMES_PUBLISHED_AT_HZ = 10.0
DRIVING_WAIT_S = 60  # the camera publishes until the node has sent 12 driving Twists, this long at most


@pytest.fixture(scope="module")
def ros(tmp_path_factory):
    with running_roscore(tmp_path_factory.mktemp("ros_home")) as env:
        yield env


@pytest.fixture(scope="module")
def node_run(tiny_config, tmp_path_factory):
    from fusionnav.data.synthetic import write_synthetic_dataset
    from fusionnav.train.trainer import train_model

    root = tmp_path_factory.mktemp("node")
    data = write_synthetic_dataset(root / "data", episodes=3, frames_per_episode=10, height=48, width=64)
    return train_model(tiny_config(data, root / "run", input_hw=(48, 64), max_epochs=3))


class Listener:
    def __init__(self, env, out: Path):
        self.out = out
        self.proc = subprocess.Popen([sys.executable, __file__, "listen", str(out)], env=env, stderr=subprocess.DEVNULL)
        wait_for(lambda: out.exists(), 30, "the listener to start")

    def messages(self, kind="twist"):
        lines = [line.split() for line in self.out.read_text().splitlines()]
        return [tuple(float(v) for v in words[1:]) for words in lines if words and words[0] == kind]

    def rosout(self) -> list[list[str]]:
        """[level, node, text] of each /rosout_agg message."""
        rows = [line.split(" ", 3) for line in self.out.read_text().splitlines()]
        return [row[1:] for row in rows if row[0] == "rosout"]

    def close(self):
        stop_process(self.proc)


def start_node(env, log_path, run, *args):
    log = open(log_path, "wb")
    return subprocess.Popen(
        [*NODE, str(run), *args], env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL
    )


def test_node_publishes_the_policys_commands_at_its_rate_and_zero_when_the_camera_stops(ros, node_run, tmp_path):
    from fusionnav.policy import load_policy

    master = xmlrpc.client.ServerProxy(ros["ROS_MASTER_URI"])
    master.setParam("/test", "/fusionnav_node/linear_velocity", 0.15)  # a ROS parameter...
    listener = Listener(ros, tmp_path / "heard.txt")
    node = start_node(
        ros,
        tmp_path / "node.log",
        node_run,
        "--rate",
        "5",
        "--max-angular-velocity",
        "10",
        "--wheel-velocities-topic",
        "/wheel_velocities",
    )  # ...and flags
    camera = None
    try:
        wait_for(lambda: listener.messages(), 60, "the node's first Twist")
        camera = Publisher(
            ros, tmp_path / "camera.log", "--rate", str(FRAMES_PUBLISHED_AT_HZ), "--cmd-vel-topic", "/teleop_unused"
        )
        wait_for(lambda: sum(m[2] != 0 for m in listener.messages()) >= 12, DRIVING_WAIT_S, "12 driving Twists")
        camera.close()
        stopped_at = time.time()
        camera = None
        wait_for(lambda: any(m[0] > stopped_at + 1.0 for m in listener.messages()), 10, "Twists after the camera")
        assert stop_process(node) == 0
        time.sleep(0.5)
    finally:
        for process in (camera, listener):
            if process is not None:
                process.close()
        stop_process(node)
    twists = listener.messages()
    driving = [m for m in twists if m[2] != 0]
    policy = load_policy(node_run)
    # every frame the camera can have sent: each encodes its index (a loaded host takes longer than 200 frames)
    sent_at_most = int(DRIVING_WAIT_S * FRAMES_PUBLISHED_AT_HZ) + 100
    expected = np.array([policy(*synthetic_frame(i), 0.001) for i in range(sent_at_most)])
    assert np.ptp(expected) > 1e-4  # the frames give the policy different answers...
    for _, angular, linear in driving:  # ...and the node gives exactly one of them: same frames, same policy
        assert linear == pytest.approx(0.15)
        assert np.min(np.abs(expected - angular)) < 1e-7
    intervals = np.diff([m[0] for m in driving])
    assert 0.15 < np.median(intervals) < 0.25  # 5 Hz
    after = [m for m in twists if m[0] > stopped_at]
    first_zero = next(m for m in after if m[1:] == (0.0, 0.0))
    assert first_zero[0] - stopped_at < 0.5 + 2 * 0.2 + 0.3  # frame timeout + two periods + transport
    assert all(m[1:] == (0.0, 0.0) for m in after if m[0] >= first_zero[0])
    assert twists[-1][1:] == (0.0, 0.0)  # and zero on shutdown
    wheels = listener.messages("wheels")
    assert len(wheels) >= len(driving)
    for left, right in wheels:  # Eq. 7 turns them back into one of the published twists
        linear, angular = 0.035 / 2 * (right + left), 0.035 / (2 * 0.115) * (right - left)
        assert min(abs(angular - a) + abs(linear - v) for _, a, v in twists) < 1e-4


def test_node_stops_the_base_and_exits_on_an_unsupported_image_encoding(ros, node_run, tmp_path):
    listener = Listener(ros, tmp_path / "heard.txt")
    node = start_node(ros, tmp_path / "node.log", node_run, "--node-name", "fusionnav_node_bad")
    camera = subprocess.Popen([sys.executable, __file__, "publish-bad"], env=ros, stderr=subprocess.DEVNULL)
    try:
        assert node.wait(timeout=60) == 2
    finally:
        stop_process(camera)
        stop_process(node)
        time.sleep(0.3)
        listener.close()
    log = (tmp_path / "node.log").read_text()
    assert "fusionnav: error: color image encoding 'yuv422' is not supported" in log
    assert listener.messages() and listener.messages()[-1][1:] == (0.0, 0.0)


def test_node_without_a_master_fails_in_one_line(node_run, tmp_path):
    env = ros_env(free_port(), tmp_path)
    started = time.monotonic()
    result = subprocess.run([*NODE, str(node_run)], env=env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1].startswith("fusionnav: error: no ROS master answers at")
    assert time.monotonic() - started < 30


def test_node_stops_and_exits_when_the_master_goes_away(node_run, tmp_path):
    with running_roscore(tmp_path / "ros_home") as env:
        node = start_node(env, tmp_path / "node.log", node_run)
        wait_for(lambda: "fusionnav_node" in (tmp_path / "node.log").read_text(), 60, "the node to start")
    try:
        assert node.wait(timeout=20) == 2
    finally:
        stop_process(node)
    assert "the ROS master at" in (tmp_path / "node.log").read_text()


def test_node_takes_the_name_parameters_and_remappings_that_roslaunch_appends(ros, node_run, tmp_path):
    master = xmlrpc.client.ServerProxy(ros["ROS_MASTER_URI"])
    master.setParam("/test", "/base_brain/rate", 4.0)  # a private parameter under the new name
    node = start_node(
        ros,
        tmp_path / "node.log",
        node_run,
        "__name:=base_brain",
        "/cmd_vel:=/base/cmd_vel",
        f"__log:={tmp_path / 'rospy.log'}",
    )

    def publishers_of(topic):
        _, _, state = master.getSystemState("/test")
        return next((nodes for name, nodes in state[0] if name == topic), [])

    try:
        wait_for(lambda: "/base_brain" in publishers_of("/base/cmd_vel"), 60, "the renamed node on the remapped topic")
        assert publishers_of("/cmd_vel") == []
        wait_for(lambda: "4 Hz" in (tmp_path / "node.log").read_text(), 30, "the node's start line")
    finally:
        assert stop_process(node) == 0
    assert "/base_brain:" in (tmp_path / "node.log").read_text()
    assert "-> /base/cmd_vel at 4 Hz" in (tmp_path / "node.log").read_text()  # the start line names the remapped topic


@pytest.mark.skipif(shutil.which("roslaunch") is None, reason="needs Debian's python3-roslaunch")
def test_roslaunch_starts_the_node_with_the_launch_files_parameters_and_the_watchdog_warns_on_rosout(
    ros, node_run, tmp_path
):
    env = roslaunch_env(ros, tmp_path)
    listener = Listener(ros, tmp_path / "heard.txt")
    log = open(tmp_path / "roslaunch.log", "wb")
    launch = subprocess.Popen(
        [
            "roslaunch",
            str(REPO / "ros1" / "launch" / "node.launch"),
            f"run:={node_run}",
            "rate:=4",
            "frame_timeout:=0.4",
        ],
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
    )
    camera = None
    try:
        wait_for(lambda: listener.messages(), 90, "the node's first Twist")
        camera = Publisher(ros, tmp_path / "camera.log", "--cmd-vel-topic", "/teleop_unused")
        wait_for(lambda: sum(m[2] != 0 for m in listener.messages()) >= 8, 60, "8 driving Twists")
        camera.close()
        camera = None
        wait_for(
            lambda: any("watchdog: base stopped, the newest frames" in row[2] for row in listener.rosout()),
            10,
            "the watchdog's warning on /rosout",
        )
        assert stop_process(launch, signal.SIGINT, timeout_s=30) == 0
        time.sleep(0.5)
    finally:
        if camera is not None:
            camera.close()
        stop_process(launch)
        listener.close()
        log.close()
    rosout = listener.rosout()
    assert any(row[1] == "/fusionnav_node" and row[2].endswith(" at 4 Hz") for row in rosout)  # the launch file's rate
    warning = next(row for row in rosout if "watchdog: base stopped, the newest frames" in row[2])
    assert (
        warning[:2] == ["4", "/fusionnav_node"] and "(timeout 0.4 s)" in warning[2]
    )  # WARN, the launch file's timeout
    assert listener.messages()[-1][1:] == (0.0, 0.0)


def test_node_on_an_exported_onnx_file_imports_no_torch(ros, node_run, tmp_path):
    pytest.importorskip("onnxruntime", reason="needs onnxruntime (pip install 'fusionnav[runtime]')")
    from fusionnav.export.onnx_export import export_onnx

    onnx_file = export_onnx(node_run, tmp_path / "node.onnx", quantize=False).path
    log_path = tmp_path / "node.log"
    with open(log_path, "wb") as log:  # -X importtime: one stderr line per module the node imports
        node = subprocess.Popen(
            [CLI[0], "-X", "importtime", *CLI[1:], "ros", "node", str(onnx_file), "--node-name", "fusionnav_node_onnx"],
            env=ros,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
        )
    try:
        wait_for(lambda: " Hz" in log_path.read_text(), 60, "the node's start line (after it loaded the policy)")
    finally:
        assert stop_process(node) == 0
    imported = [
        line.split("|")[-1].strip() for line in log_path.read_text().splitlines() if line.startswith("import time:")
    ]
    assert "fusionnav.policy.onnx_policy" in imported and "onnxruntime" in imported
    assert [name for name in imported if name.split(".")[0] == "torch"] == []


def test_ros_remapping_arguments_are_refused_by_commands_that_are_not_ros_nodes(tmp_path):
    result = subprocess.run(
        [*CLI, "data", "info", str(tmp_path), "__name:=x"], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 2 and "only apply to 'fusionnav ros node'" in result.stderr


def test_flags_win_over_ros_parameters_which_win_over_defaults():
    from fusionnav.ros.control import NodeSettings

    params = {"rate": 10, "linear_velocity": 0.2, "color_topic": "/cam/rgb"}
    settings = NodeSettings.resolve(
        {"rate": 2.0, "linear_velocity": None}, lambda name, default: params.get(name, default)
    )
    assert settings.rate == 2.0 and settings.linear_velocity == 0.2 and settings.color_topic == "/cam/rgb"
    assert settings.frame_timeout == 0.5 and isinstance(settings.rate, float)


# ---------------------------------------------------------------- helper processes


def _listen(out: str) -> None:
    import threading

    from fusionnav.ros.env import import_ros

    rospy = import_ros("rospy")
    geometry_msgs, std_msgs = import_ros("geometry_msgs.msg"), import_ros("std_msgs.msg")
    rospy.init_node("listener", anonymous=True, disable_signals=True)
    lock = threading.Lock()
    handle = open(out, "a", buffering=1)

    def write(line):
        with lock:
            handle.write(line + "\n")

    rospy.Subscriber(
        "/cmd_vel",
        geometry_msgs.Twist,
        lambda m: write(f"twist {time.time():.6f} {m.angular.z!r} {m.linear.x!r}"),
        tcp_nodelay=True,
    )
    rospy.Subscriber(
        "/wheel_velocities",
        std_msgs.Float32MultiArray,
        lambda m: write(f"wheels {m.data[0]!r} {m.data[1]!r}"),
        tcp_nodelay=True,
    )
    rospy.Subscriber(
        "/rosout_agg", import_ros("rosgraph_msgs.msg").Log, lambda m: write(f"rosout {m.level} {m.name} {m.msg}")
    )
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    stop.wait()
    rospy.signal_shutdown("done")


def _publish_bad() -> None:
    from fusionnav.ros.env import import_ros
    from fusionnav.ros.images import depth_image_fields

    rospy = import_ros("rospy")
    sensor_msgs = import_ros("sensor_msgs.msg")
    rospy.init_node("bad_camera", disable_signals=True)
    color_pub = rospy.Publisher("/camera/color/image_raw", sensor_msgs.Image, queue_size=10)
    depth_pub = rospy.Publisher("/camera/aligned_depth_to_color/image_raw", sensor_msgs.Image, queue_size=10)
    rgb, depth_mm = synthetic_frame(0)
    while not rospy.is_shutdown():
        stamp = rospy.Time.now()
        color = sensor_msgs.Image(height=48, width=64, encoding="yuv422", step=128, data=bytes(48 * 128))
        depth = sensor_msgs.Image(**depth_image_fields(depth_mm))
        color.header.stamp = depth.header.stamp = stamp
        color_pub.publish(color)
        depth_pub.publish(depth)
        time.sleep(0.1)


if __name__ == "__main__":
    {"listen": lambda: _listen(sys.argv[2]), "publish-bad": _publish_bad}[sys.argv[1]]()
