"""`fusionnav ros2 node` and `fusionnav ros2 record` with real rclpy and Fast DDS on loopback: a camera +
teleop process, a listener process and fusionnav itself all run in the ROS 2 venv (.venv-ros2),
each test in a ROS domain of its own; this process only trains and exports the policy and checks."""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import time

import numpy as np
import pytest

from fusionnav.data.episodes import Episode, close_unfinished, list_episodes
from ros2_helpers import Helper, Listener, ros2_cli, ros2_env, ros2_missing

from ros_helpers import (
    cli_main,
    command_for,
    frames_on_disk,
    index_from_color,
    index_from_depth,
    stop_process,
    synthetic_frame,
    wait_for,
)

MISSING = ros2_missing()
needs_ros2 = pytest.mark.skipif(MISSING is not None, reason=f"needs ROS 2: {MISSING}")
DOMAIN = 10 + os.getpid() % 80  # this run's camera tests use DOMAIN and DOMAIN + 1 (10-90)
# the node that must find itself alone: a domain no camera test of any run uses, so that a camera left over from
# another run on this host cannot answer it
ALONE_DOMAIN = 92 + os.getpid() % 10
RATE_HZ = 10.0  # the camera's


@pytest.fixture(scope="module")
def onnx_policy(tiny_config, tmp_path_factory):
    pytest.importorskip("onnxruntime", reason="needs onnxruntime (pip install 'fusionnav[runtime]')")
    from fusionnav.data.synthetic import write_synthetic_dataset
    from fusionnav.export.onnx_export import export_onnx
    from fusionnav.train.trainer import train_model

    root = tmp_path_factory.mktemp("ros2")
    data = write_synthetic_dataset(root / "data", episodes=3, frames_per_episode=10, height=48, width=64)
    run = train_model(tiny_config(data, root / "run", input_hw=(48, 64), max_epochs=1))
    return export_onnx(run, root / "node.onnx", data_dir=data, quantize=False).path


def episode_dirs(data):
    return sorted(p for p in (data / "episodes").iterdir() if p.is_dir()) if (data / "episodes").exists() else []


@needs_ros2
def test_ros2_node_drives_from_the_camera_and_sends_zero_within_a_period_and_the_timeout_of_silence(
    onnx_policy, tmp_path
):
    from fusionnav.policy import load_policy

    env = ros2_env(DOMAIN)
    camera = Helper(env, tmp_path / "camera.log", "publish", "--rate", str(RATE_HZ))
    listener = Listener(env, tmp_path / "heard.txt", "/base/cmd_vel", stamped=True)
    log_path = tmp_path / "node.log"
    with open(log_path, "wb") as log:
        node = subprocess.Popen(
            ros2_cli("ros2", "node", str(onnx_policy), "--max-angular-velocity", "10", "--ros-args")
            + ["-p", "rate:=5", "-p", "linear_velocity:=0.15", "-p", "cmd_vel_stamped:=true"]
            + ["-r", "/cmd_vel:=/base/cmd_vel", "-r", "__node:=brain"],
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
        )
    try:
        assert camera.request("ping") == "pong"
        wait_for(lambda: sum(m[2] != 0 for m in listener.twists()) >= 10, 60, "10 driving TwistStamped")
        silent_from = float(camera.request("camera off").split()[1])
        wait_for(lambda: any(m[0] > silent_from + 1.5 for m in listener.twists()), 10, "Twists after the camera")
        assert stop_process(node) == 0
        time.sleep(0.5)
    finally:
        stop_process(node)
        camera.close()
        listener.close()
    twists = listener.twists()
    driving = [m for m in twists if m[2] != 0 and m[0] < silent_from]
    policy = load_policy(onnx_policy)
    expected = np.array([policy(*synthetic_frame(i), 0.001) for i in range(300)])
    assert np.ptp(expected) > 1e-4  # the frames give the policy different answers, and the node one of them
    for _, angular, linear in driving:
        assert linear == pytest.approx(0.15)
        assert np.min(np.abs(expected - angular)) < 1e-5
    first_zero = next(m for m in twists if m[0] > silent_from and m[1:] == (0.0, 0.0))
    assert first_zero[0] - silent_from < 0.2 + 0.5 + 0.3  # one period + frame timeout + transport
    assert all(m[1:] == (0.0, 0.0) for m in twists if m[0] >= first_zero[0])
    assert twists[-1][1:] == (0.0, 0.0)  # and zero on shutdown
    rosout = [row for row in listener.lines("rosout") if row[1] == "brain"]  # [level, node, text]
    assert any(row[2].endswith(" -> /base/cmd_vel at 5 Hz") for row in rosout)  # -p rate:=5, the remapped topic
    assert any(row[0] == "30" and "watchdog: base stopped, the newest frames are" in row[2] for row in rosout)  # WARN


@needs_ros2
def test_ros2_recorder_follows_its_services_and_a_sigkill_loses_no_flushed_frame(tmp_path):
    env = ros2_env(DOMAIN + 1)
    data = tmp_path / "data"
    camera = Helper(env, tmp_path / "camera.log", "publish", "--rate", str(RATE_HZ))
    recorder = None
    try:
        assert camera.request("ping") == "pong"
        missing = subprocess.run(
            ros2_cli("ros2", "record", "--out", str(data), "--cmd-vel-topic", "/teleop", "--topic-wait", "5"),
            env=env,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert missing.returncode == 2
        assert (
            missing.stderr.strip()
            .splitlines()[-1]
            .startswith("fusionnav: error: nothing publishes /teleop after 5 s (nodes seen: /fake_camera")
        )
        with open(tmp_path / "recorder.log", "wb") as log:
            recorder = subprocess.Popen(
                ros2_cli("ros2", "record", "--out", str(data), "--max-command-age", "0.3", "--fsync-every", "0"),
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
            )
        wait_for(lambda: episode_dirs(data) and frames_on_disk(episode_dirs(data)[0]) >= 8, 60, "8 frames on disk")
        answer = camera.request("stop")
        assert answer.startswith("True ros-") and answer.endswith(" frames")
        assert camera.request("start").startswith("True ros-")
        wait_for(lambda: len(episode_dirs(data)) == 2 and frames_on_disk(episode_dirs(data)[1]) >= 5, 30, "episode 2")
        on_disk_before_kill = frames_on_disk(episode_dirs(data)[1])
        stop_process(recorder, signal.SIGKILL)
    finally:
        if recorder is not None:
            stop_process(recorder)
        camera.close()
    close_unfinished(data)  # a SIGKILL leaves the episode marked unfinished; its frames are kept
    first, killed = list_episodes(data)
    assert len(first) == int(answer.split()[-2]) and len(killed) >= on_disk_before_kill
    for episode in (first, killed):
        assert episode.meta.source == "ros2" and episode.meta.intrinsics.fx == 50.0
        for i in range(len(episode)):  # the pairing rule: its own depth, a command at most 0.3 s old
            frame = index_from_depth(episode.depth[i])
            assert index_from_color(episode.color[i]) == frame
            label = round(episode.angular_velocity_radps[i] / command_for(1)[0])
            assert -1 <= frame - label <= 3, (i, frame, label)
    assert len(Episode(episode_dirs(data)[0])) == len(first)


@needs_ros2
def test_ros2_node_alone_on_its_domain_is_one_clear_error(onnx_policy):
    result = subprocess.run(
        ros2_cli("ros2", "node", str(onnx_policy), "--topic-wait", "1"),
        env=ros2_env(ALONE_DOMAIN),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert (
        result.stderr.strip()
        .splitlines()[-1]
        .startswith("fusionnav: error: no other ROS 2 node is visible after 1 s (ROS_DOMAIN_ID=")
    )


@pytest.mark.skipif(importlib.util.find_spec("rclpy") is not None, reason="rclpy is installed here")
def test_ros2_commands_without_rclpy_say_how_to_install_it(tmp_path, capsys):
    assert cli_main("ros2", "record", "--out", tmp_path / "data") == 2
    assert capsys.readouterr().err.startswith(
        "fusionnav: error: cannot import ROS 2's rclpy (No module named 'rclpy'); make a virtual environment"
    )
