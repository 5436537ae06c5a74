"""`fusionnav drive`: replayed episodes -> policy -> serial base, and every way it can fail."""

import ctypes.util
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from fusionnav.cli import main
from fusionnav.data.episodes import list_episodes
from fusionnav.data.synthetic import write_synthetic_dataset
from fusionnav.policy import load_policy
from fusionnav.robot.base_emulator import EmulatedBase
from fusionnav.robot.frames import ReplayFrameSource
from fusionnav.robot.loop import ControlLoop, LoopConfig
from fusionnav.train.trainer import train_model


@pytest.fixture(scope="module")
def robot_data(tmp_path_factory):
    return write_synthetic_dataset(tmp_path_factory.mktemp("robot") / "data", episodes=3, frames_per_episode=10)


@pytest.fixture(scope="module")
def robot_run(tiny_config, robot_data, tmp_path_factory):
    return train_model(tiny_config(robot_data, tmp_path_factory.mktemp("robot") / "run", max_epochs=1))


@pytest.fixture
def emulator():
    base = EmulatedBase()
    yield base
    base.close()


def wheel_lines(emulator):
    return [line for _, line in emulator.received if line.startswith("V ")]


def test_replay_hands_out_frames_at_their_recorded_times(robot_data):
    now = [0.0]
    source = ReplayFrameSource(robot_data, episode="toy-001", clock=lambda: now[0])
    first = source.latest()
    now[0] = 0.45  # the synthetic episodes are recorded at 5 Hz
    third = source.latest()
    now[0] = 10.0
    last = source.latest()
    episode = list_episodes(robot_data)[1]
    assert np.array_equal(first.color, episode.color[0]) and np.array_equal(third.depth, episode.depth[2])
    assert third.timestamp_s == pytest.approx(0.4) and last.sequence == len(episode) and source.finished
    assert third.color.flags.writeable


def test_drive_replays_episodes_and_sends_the_policys_wheel_velocities(robot_run, robot_data, emulator, capsys):
    rc = main(
        [
            "drive",
            str(robot_run),
            "--replay",
            str(robot_data),
            "--episode",
            "toy-000",
            "--speed",
            "0.5",  # 4 s: time for a loaded CPU's slow first policy calls, which miss their deadline
            "--port",
            emulator.port,
            "--stats",
        ]
    )
    assert rc == 0
    policy = load_policy(robot_run)
    loop = ControlLoop(None, policy, None, config=LoopConfig())
    episode = list_episodes(robot_data)[0]
    expected = set()
    for color, depth in zip(episode.color, episode.depth):
        command = loop.command_for(policy(np.array(color), np.array(depth), episode.meta.depth_scale_m))
        expected.add(f"{command.left_wheel_radps:.4f} {command.right_wheel_radps:.4f}")
    sent = [line.split(" ", 2)[2] for line in wheel_lines(emulator)]
    assert len(sent) >= 2 and set(sent) <= expected  # how many frames a period sees depends on the CPU
    assert emulator.received[-1][1].startswith("S ") and emulator.wheel_radps == (0.0, 0.0)
    out = capsys.readouterr().out
    assert "latency p50" in out and "missed 200 ms deadlines" in out


def test_drive_ends_with_one_error_line_when_the_serial_port_goes_away(robot_run, robot_data, emulator, capsys):
    pulled = []

    def pull_the_cable_once_driving():  # a loaded CPU can make the policy's first calls miss their deadline
        deadline = time.monotonic() + 30
        while not wheel_lines(emulator) and time.monotonic() < deadline:
            time.sleep(0.02)
        pulled.append(time.monotonic())
        emulator.disconnect()

    threading.Thread(target=pull_the_cable_once_driving).start()
    rc = main(["drive", str(robot_run), "--replay", str(robot_data), "--port", emulator.port, "--rate", "2"])
    assert rc == 2 and time.monotonic() - pulled[0] < 5
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("fusionnav: error: serial port") and "is gone" in err[-1]
    assert wheel_lines(emulator)


def test_drive_with_a_missing_model_never_touches_the_base(tmp_path, emulator, capsys):
    rc = main(["drive", str(tmp_path / "no-such-run"), "--port", emulator.port])
    assert rc == 2 and "does not exist" in capsys.readouterr().err
    assert emulator.received == []


def test_drive_with_an_unavailable_onnx_provider_never_touches_the_base(
    robot_run, robot_data, tmp_path, emulator, capsys
):
    from fusionnav.export.onnx_export import export_onnx

    onnx_file = export_onnx(robot_run, tmp_path / "model.onnx", data_dir=robot_data, quantize=False).path
    rc = main(
        [
            "drive",
            str(onnx_file),
            "--replay",
            str(robot_data),
            "--port",
            emulator.port,
            "--onnx-providers",
            "CUDAExecutionProvider",
        ]
    )
    assert rc == 2 and "CUDAExecutionProvider is not available" in capsys.readouterr().err
    assert emulator.received == []


@pytest.mark.parametrize("command", [["drive"], ["ros", "node"]])
@pytest.mark.parametrize("frame_timeout", ["nan", "inf", "0", "-0.5"])
def test_a_frame_timeout_that_is_not_finite_and_positive_is_refused_in_one_line(
    command, frame_timeout, tmp_path, capsys
):
    assert main([*command, str(tmp_path / "run.onnx"), f"--frame-timeout={frame_timeout}"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fusionnav: error: --frame-timeout must be a finite number") and err.count("\n") == 1


def test_drive_without_pyrealsense2_says_how_to_install_it(robot_run, emulator, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)
    assert main(["drive", str(robot_run), "--port", emulator.port]) == 2
    assert "pip install 'fusionnav[realsense]'" in capsys.readouterr().err
    assert emulator.received == []


def test_drive_without_a_camera_says_no_realsense_camera_found(robot_run, emulator, capsys):
    try:
        import pyrealsense2  # noqa: F401
    except ImportError as err:
        if ctypes.util.find_library("usb-1.0") is None:
            pytest.skip(f"pyrealsense2 needs libusb-1.0 (apt-get install libusb-1.0-0): {err}")
        pytest.skip(f"needs pyrealsense2 (pip install 'fusionnav[realsense]'): {err}")
    assert main(["drive", str(robot_run), "--port", emulator.port]) == 2
    assert "no RealSense camera found" in capsys.readouterr().err
    assert emulator.received == []


def test_sigterm_stops_the_base_and_exits_cleanly(robot_run, robot_data, emulator):
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "fusionnav.cli",
            "drive",
            str(robot_run),
            "--replay",
            str(robot_data),
            "--port",
            emulator.port,
            "--rate",
            "2",
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 30
        while not wheel_lines(emulator) and time.monotonic() < deadline and process.poll() is None:
            time.sleep(0.05)
        assert wheel_lines(emulator), "drive never sent a wheel command"
        os.kill(process.pid, signal.SIGTERM)
        assert process.wait(timeout=10) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert emulator.received[-1][1].startswith("S ") and emulator.wheel_radps == (0.0, 0.0)
