"""A bag recorded by Debian's own `rosbag record` from live topics imports like any other."""

from __future__ import annotations

import shutil
import subprocess

import pytest

from fusionnav.data.episodes import list_episodes

from ros_helpers import (
    PUBLISHER_NEEDS,
    Publisher,
    cli_main,
    command_for,
    index_from_color,
    index_from_depth,
    running_roscore,
    skip_unless_ros_imports,
)

pytestmark = pytest.mark.skipif(
    shutil.which("rosbag") is None or shutil.which("roscore") is None, reason="needs Debian's ROS 1 (roscore, rosbag)"
)
skip_unless_ros_imports(*PUBLISHER_NEEDS, "rosbag")

TOPICS = [
    "/camera/color/image_raw",
    "/camera/aligned_depth_to_color/image_raw",
    "/cmd_vel",
    "/camera/color/camera_info",
]


def test_a_bag_from_rosbag_record_imports_with_labels_matching_images(tmp_path, capsys):
    bag = tmp_path / "teleop.bag"
    with running_roscore(tmp_path / "ros_home") as env:
        publisher = Publisher(
            env, tmp_path / "publisher.log", "--rate", "10", "--color-encoding", "bgr8", "--depth-encoding", "32FC1"
        )
        try:
            subprocess.run(
                ["rosbag", "record", "-O", str(bag), "--duration=2", *TOPICS],
                env=env,
                check=True,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                stdin=subprocess.DEVNULL,
                timeout=60,
            )
        finally:
            publisher.close()

    assert cli_main("import-bag", bag, "--out", tmp_path / "data") == 0
    out = capsys.readouterr().out
    assert f"{bag} -> episode teleop: " in out
    [episode] = list_episodes(tmp_path / "data")
    assert len(episode) >= 10  # about 2 s at 10 Hz
    for i in range(len(episode)):
        frame = index_from_depth(episode.depth[i])
        assert index_from_color(episode.color[i]) == frame
        # the command for frame k goes out 20 ms before it: k itself, or k - 1 if it came late
        assert episode.angular_velocity_radps[i] in (
            pytest.approx(command_for(frame)[0]),
            pytest.approx(command_for(frame - 1)[0]),
        )
    assert episode.meta.extra["encodings"] == {"color": "bgr8", "depth": "32FC1"}
    assert episode.meta.intrinsics.fx == 50.0
