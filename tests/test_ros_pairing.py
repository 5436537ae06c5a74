"""The pairing rule: color+depth by stamp, labelled by the most recent command no older than a max age."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from fusionnav.errors import UserError
from fusionnav.ros.pairing import Command, CommandHistory, FrameCounts, match_color_depth, twist_to_command
from fusionnav.ros.topics import CameraTopics, camera_info_topic_for, check_topic_type


def history(*times, max_age=0.5):
    commands = CommandHistory(max_age)
    for t in times:
        commands.add(Command(t, angular_velocity_radps=t, linear_velocity_mps=0.1))
    return commands


def test_frame_takes_the_most_recent_command_at_or_before_it():
    commands = history(1.0, 1.2, 1.4)
    assert commands.label_for(1.3).time_s == 1.2
    assert commands.label_for(1.4).time_s == 1.4
    assert commands.label_for(1.5).time_s == 1.4


def test_frame_without_a_command_within_max_age_gets_none():
    commands = history(1.0, max_age=0.5)
    assert commands.label_for(0.9) is None  # nothing yet
    assert commands.label_for(1.5).time_s == 1.0  # exactly max age is still fresh
    assert commands.label_for(1.5001) is None


def test_commands_arriving_out_of_order_are_kept_sorted():
    commands = history(2.0, 1.0, 1.5)
    assert commands.label_for(1.7).time_s == 1.5


def test_forgetting_old_commands_does_not_change_any_later_label():
    commands = history(0.0, 1.0, 2.0, 2.4, max_age=0.5)
    commands.forget_before(2.5)
    assert len(commands) == 2
    assert commands.label_for(2.5).time_s == 2.4
    assert commands.label_for(3.0) is None


def test_twist_and_twist_stamped_give_angular_z_and_linear_x():
    twist = SimpleNamespace(linear=SimpleNamespace(x=0.1), angular=SimpleNamespace(z=-0.4))
    assert twist_to_command(twist, 3.0) == Command(3.0, -0.4, 0.1)
    assert twist_to_command(SimpleNamespace(header=None, twist=twist), 3.0) == Command(3.0, -0.4, 0.1)


def test_identical_stamps_pair_one_to_one():
    assert match_color_depth([0.0, 0.1, 0.2], [0.0, 0.1, 0.2]) == [(0, 0), (1, 1), (2, 2)]


def test_approximate_stamps_pair_with_their_mutual_nearest_within_slop():
    color = [0.000, 0.033, 0.066, 0.100]
    depth = [0.004, 0.036, 0.300, 0.101]  # the third depth has no color near it
    assert match_color_depth(color, depth, slop_s=0.01) == [(0, 0), (1, 1), (3, 3)]


def test_two_colors_never_share_one_depth():
    assert match_color_depth([0.0, 0.01], [0.004], slop_s=0.02) == [(0, 0)]


def test_nothing_pairs_beyond_the_slop_or_with_an_empty_side():
    assert match_color_depth([0.0, 1.0], [0.05, 1.05], slop_s=0.02) == []
    assert match_color_depth([], [0.0]) == []


def test_counts_describe_what_was_dropped_and_why():
    counts = FrameCounts(color=12, depth=10, commands=9, pairs=10, written=6, stale_command=3, unreadable=1)
    assert counts.dropped == 4
    assert counts.describe(0.5) == (
        "6 frames written from 10 color+depth pairs; dropped 4 "
        "(3 without a command in the last 0.5 s, 1 unreadable); "
        "2 color and 0 depth images had no partner"
    )
    assert FrameCounts(color=2, depth=2, pairs=2, written=2).describe(0.5).endswith("; none dropped")


def test_camera_info_topic_defaults_beside_the_color_topic():
    assert camera_info_topic_for("/camera/color/image_raw") == "/camera/color/camera_info"
    assert camera_info_topic_for("/camera/color/image_raw/compressed") == "/camera/color/camera_info"
    assert CameraTopics().camera_info == "/camera/color/camera_info"
    assert "camera_info" not in CameraTopics(camera_info="").by_role()


def test_topic_type_check_names_the_topic_the_types_and_the_option():
    assert check_topic_type("color", "/c", "sensor_msgs/msg/CompressedImage") == "sensor_msgs/CompressedImage"
    with pytest.raises(
        UserError,
        match=r"topic /cmd_vel carries sensor_msgs/Image, but the command topic takes "
        r"geometry_msgs/Twist or geometry_msgs/TwistStamped; pass --cmd-vel-topic",
    ):
        check_topic_type("command", "/cmd_vel", "sensor_msgs/msg/Image")
