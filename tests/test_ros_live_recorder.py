"""`fusionnav ros record` end to end: a real roscore on 127.0.0.1, a camera + teleop publisher in
another process, the recorder in a third; killed with SIGKILL mid-episode, driven by its
services and topic, stopped by Ctrl-C."""

from __future__ import annotations

import shutil
import signal
import subprocess

import pytest

from fusionnav.data.episodes import Episode, close_unfinished, list_episodes

from ros_helpers import (
    RECORDER_NEEDS,
    REPO,
    CliProcess,
    Publisher,
    command_for,
    frames_on_disk,
    free_port,
    index_from_color,
    index_from_depth,
    ros_env,
    roslaunch_env,
    running_roscore,
    skip_unless_ros_imports,
    stop_process,
    wait_for,
)

pytestmark = pytest.mark.skipif(shutil.which("roscore") is None, reason="needs Debian's ROS 1 (roscore)")
skip_unless_ros_imports(*RECORDER_NEEDS)

RATE_HZ = 10.0


@pytest.fixture(scope="module")
def ros(tmp_path_factory):
    with running_roscore(tmp_path_factory.mktemp("ros_home")) as env:
        yield env


def episode_dirs(data):
    return sorted(p for p in (data / "episodes").iterdir() if p.is_dir()) if (data / "episodes").exists() else []


def assert_labels_follow_the_rule(episode, max_age_s):
    """Each frame's label is a command sent at or before that frame, at most max_age_s before it."""
    exact = 0
    for i in range(len(episode)):
        frame = index_from_depth(episode.depth[i])
        assert index_from_color(episode.color[i]) == frame
        label = round(episode.angular_velocity_radps[i] / command_for(1)[0])
        # Pairing is by receive time: on a loaded machine the command sent just after a frame can
        # arrive before that frame's color + depth pair is complete, so one frame ahead is allowed.
        assert -1 <= frame - label <= round(max_age_s * RATE_HZ), (i, frame, label)
        assert episode.linear_velocity_mps[i] == pytest.approx(0.1)
        exact += abs(label - frame) <= 1
    assert exact >= 0.6 * len(episode)  # mostly the command sent next to the frame


def test_a_recorder_killed_mid_episode_keeps_every_frame_it_wrote(ros, tmp_path):
    data = tmp_path / "data"
    publisher = Publisher(ros, tmp_path / "publisher.log", "--rate", str(RATE_HZ))
    try:
        recorder = CliProcess(
            ros,
            tmp_path / "recorder.log",
            "ros",
            "record",
            "--out",
            str(data),
            "--max-command-age",
            "0.3",
            "--fsync-every",
            "0",
        )
        seen = wait_for(
            lambda: episode_dirs(data) and frames_on_disk(episode_dirs(data)[0]) >= 12, 30, "12 frames on disk"
        )
        assert seen
        on_disk_before_kill = frames_on_disk(episode_dirs(data)[0])
        recorder.stop(signal.SIGKILL)
        [killed] = episode_dirs(data)
        close_unfinished(data)  # a SIGKILL leaves the episode marked unfinished; its frames are kept
        episode = Episode(killed)
        assert len(episode) >= on_disk_before_kill
        assert_labels_follow_the_rule(episode, 0.3)
        assert episode.meta.intrinsics.fx == 50.0

        # The same dataset takes the next session's episode beside the killed one.
        again = CliProcess(ros, tmp_path / "again.log", "ros", "record", "--out", str(data))
        wait_for(
            lambda: len(episode_dirs(data)) == 2 and frames_on_disk(episode_dirs(data)[1]) >= 3, 30, "a second episode"
        )
        assert again.stop(signal.SIGTERM) == 0
        assert "recorded 1 episodes" in again.output()
        assert [len(e) >= 3 for e in list_episodes(data)] == [True, True]
        assert len(Episode(killed)) == len(episode)  # the killed episode is untouched
    finally:
        publisher.close()


def test_episodes_follow_the_start_and_stop_services_and_topic_and_drops_are_reported(ros, tmp_path):
    data = tmp_path / "data"
    # No command for frames 10-19 of every 20 (1 s of 2): the frames deep in that gap must be dropped.
    publisher = Publisher(
        ros,
        tmp_path / "publisher.log",
        "--rate",
        str(RATE_HZ),
        "--color-encoding",
        "bgr8",
        "--depth-encoding",
        "32FC1",
        "--command-gap",
        "10:20:20",
    )
    try:
        recorder = CliProcess(
            ros,
            tmp_path / "recorder.log",
            "ros",
            "record",
            "--out",
            str(data),
            "--idle",
            "--max-command-age",
            "0.25",
            "--environment",
            "test bench",
        )
        recorder.wait_for_output("idle: start an episode")
        assert episode_dirs(data) == []
        started = publisher.request("start")
        assert started.startswith("True ros-")
        wait_for(lambda: episode_dirs(data) and frames_on_disk(episode_dirs(data)[0]) >= 16, 30, "16 frames")
        assert publisher.request("stop").startswith(f"True {started.split()[1]}: ")
        output = recorder.wait_for_output("stopped after")
        assert "without a command in the last 0.25 s" in output

        [first] = list_episodes(data)
        frames = [index_from_depth(first.depth[i]) for i in range(len(first))]
        assert not any(13 <= frame % 20 < 20 for frame in frames)  # last command >= 0.4 s old
        assert_labels_follow_the_rule(first, 0.25)
        assert first.meta.extra["encodings"] == {"color": "bgr8", "depth": "32FC1"}
        assert first.meta.environment == "test bench"

        assert publisher.request("topic true") == "sent"
        wait_for(
            lambda: len(episode_dirs(data)) == 2 and frames_on_disk(episode_dirs(data)[1]) >= 3,
            30,
            "frames of a second episode",
        )
        assert publisher.request("topic false") == "sent"
        recorder.wait_for_output("stopped after", count=2)
        length = len(list_episodes(data)[1])
        assert recorder.stop(signal.SIGINT) == 0
        assert "recorded 2 episodes" in recorder.output()
        assert len(list_episodes(data)[1]) == length  # idle after the topic stopped it
    finally:
        publisher.close()


def test_a_topic_with_the_wrong_message_type_is_one_clear_error(ros, tmp_path):
    publisher = Publisher(ros, tmp_path / "publisher.log", "--rate", str(RATE_HZ))
    try:
        recorder = CliProcess(
            ros,
            tmp_path / "recorder.log",
            "ros",
            "record",
            "--out",
            str(tmp_path / "data"),
            "--cmd-vel-topic",
            "/camera/color/image_raw",
        )
        assert recorder.proc.wait(30) == 2
        assert recorder.output().strip().splitlines()[-1] == (
            "fusionnav: error: topic /camera/color/image_raw carries sensor_msgs/Image, but the command topic "
            "takes geometry_msgs/Twist or geometry_msgs/TwistStamped; pass --cmd-vel-topic to pick another topic"
        )
        recorder.stop()
    finally:
        publisher.close()


@pytest.mark.skipif(shutil.which("roslaunch") is None, reason="needs Debian's python3-roslaunch")
def test_roslaunch_starts_the_recorder_with_the_launch_files_settings_and_ctrl_c_ends_it(ros, tmp_path):
    data = tmp_path / "data"
    publisher = Publisher(ros, tmp_path / "publisher.log", "--rate", str(RATE_HZ), "--cmd-vel-topic", "/teleop/cmd_vel")
    log = open(tmp_path / "roslaunch.log", "wb")
    launch = subprocess.Popen(
        [
            "roslaunch",
            str(REPO / "ros1" / "launch" / "record.launch"),
            f"out:={data}",
            "environment:=lab corridor",
            "cmd_vel_topic:=/teleop/cmd_vel",
            "max_command_age:=0.3",
        ],
        env=roslaunch_env(ros, tmp_path),
        stdout=log,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
    )
    try:
        wait_for(lambda: episode_dirs(data) and frames_on_disk(episode_dirs(data)[0]) >= 5, 60, "5 frames on disk")
        assert stop_process(launch, signal.SIGINT, timeout_s=30) == 0
    finally:
        stop_process(launch)
        publisher.close()
        log.close()
    assert "recorded 1 episodes" in (tmp_path / "roslaunch.log").read_text()
    [episode] = list_episodes(data)
    assert episode.meta.environment == "lab corridor"  # quoted through the launch file's args
    assert len(episode) >= 5
    assert_labels_follow_the_rule(episode, 0.3)  # labelled from the launch file's command topic


def test_no_reachable_master_is_one_clear_error(tmp_path):
    env = ros_env(free_port(), tmp_path)
    recorder = CliProcess(env, tmp_path / "recorder.log", "ros", "record", "--out", str(tmp_path / "data"))
    assert recorder.proc.wait(30) == 2
    assert recorder.output().strip().splitlines() == [
        f"fusionnav: error: no ROS master answers at {env['ROS_MASTER_URI']}; start 'roscore' or set "
        "ROS_MASTER_URI (and ROS_IP) to the robot's master"
    ]
    recorder.stop()
