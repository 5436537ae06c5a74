"""One name per thing across the commands: the renamed options' old spellings still work, say once on stderr
that they are deprecated and what to use, and stay out of --help; the nodes' help names each ROS's parameters."""

import argparse

import pytest

from fusionnav.cli import build_parser

PARSER = build_parser()

# old spelling in a command line -> (the command line, the option's dest, the value it sets, the new spelling)
ALIASES = {
    "ros record --command-topic": (
        ["ros", "record", "--out", "data", "--command-topic", "/teleop/cmd_vel"],
        "cmd_vel_topic",
        "/teleop/cmd_vel",
        "--cmd-vel-topic",
    ),
    "ros2 record --command-topic": (
        ["ros2", "record", "--out", "data", "--command-topic", "/teleop/cmd_vel"],
        "cmd_vel_topic",
        "/teleop/cmd_vel",
        "--cmd-vel-topic",
    ),
    "import-bag --command-topic": (
        ["import-bag", "run.bag", "--out", "data", "--command-topic", "/teleop/cmd_vel"],
        "cmd_vel_topic",
        "/teleop/cmd_vel",
        "--cmd-vel-topic",
    ),
    "train --workers": (
        ["train", "--model", "netemb", "--data", "data", "--out", "run", "--workers", "3"],
        "loader_workers",
        3,
        "--loader-workers",
    ),
    "lr-search --workers": (
        ["lr-search", "--model", "netemb", "--data", "data", "--out", "run", "--workers", "0"],
        "loader_workers",
        0,
        "--loader-workers",
    ),
    "sim record --width": (
        ["sim", "record", "--episodes", "1", "--out", "data", "--width", "160"],
        "camera_hw",
        (240, 160),
        "--camera-hw H W",
    ),
    "navigate --height": (["navigate", "--demonstrator", "--height", "90"], "camera_hw", (90, 424), "--camera-hw H W"),
    "drive --camera-size": (["drive", "run", "--camera-size", "480x848"], "camera_hw", (480, 848), "--camera-hw H W"),
}


@pytest.mark.parametrize("case", ALIASES)
def test_an_old_spelling_sets_the_new_option_and_says_it_is_deprecated_in_one_line(case, capsys):
    argv, dest, value, new = ALIASES[case]
    old = argv[-2]
    args = PARSER.parse_args(argv)
    assert tuple(getattr(args, dest)) == value if isinstance(value, tuple) else getattr(args, dest) == value
    assert capsys.readouterr().err.splitlines() == [f"fusionnav: warning: {old} is deprecated; use {new}"]


def test_width_and_height_together_set_both_sides_of_camera_hw(capsys):
    args = PARSER.parse_args(["sim", "show", "--out", "w.png", "--width", "160", "--height", "90"])
    assert tuple(args.camera_hw) == (90, 160)
    assert len(capsys.readouterr().err.splitlines()) == 2  # one line per old option


def test_the_new_spellings_say_nothing(capsys):
    args = PARSER.parse_args(["sim", "show", "--out", "w.png", "--camera-hw", "90", "160"])
    assert args.camera_hw == [90, 160]
    args = PARSER.parse_args(["ros", "record", "--out", "data", "--cmd-vel-topic", "/teleop/cmd_vel"])
    assert args.cmd_vel_topic == "/teleop/cmd_vel"
    assert capsys.readouterr().err == ""


def test_an_old_spelling_left_out_keeps_the_new_options_default():
    assert PARSER.parse_args(["sim", "record", "--episodes", "1", "--out", "data"]).camera_hw == (240, 424)
    assert PARSER.parse_args(["drive", "run"]).camera_hw == (360, 640)
    assert PARSER.parse_args(["train", "--model", "netemb", "--data", "d", "--out", "r"]).loader_workers == 2


def _help(*command: str) -> str:
    parser = PARSER
    for name in command:
        (subcommands,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        parser = subcommands.choices[name]
    return parser.format_help()


@pytest.mark.parametrize(
    "command, old",
    [
        (("ros", "record"), "--command-topic"),
        (("import-bag",), "--command-topic"),
        (("train",), "--workers"),
        (("sim", "record"), "--width"),
        (("sim", "show"), "--height"),
        (("drive",), "--camera-size"),
    ],
)
def test_help_shows_only_the_new_spelling(command, old):
    text = _help(*command)
    assert old not in text
    assert any(new in text for new in ("--cmd-vel-topic", "--loader-workers", "--camera-hw H W"))


def test_the_same_thing_has_the_same_option_name_in_every_command():
    assert "--cmd-vel-topic" in _help("ros", "record") and "--cmd-vel-topic" in _help("ros2", "node")
    assert "--camera-hw H W" in _help("drive") and "--camera-hw H W" in _help("navigate")
    assert "--input-hw H W" in _help("train") and "--input-hw H W" in _help("models")


def test_node_help_names_each_ros_generations_parameter_syntax():
    ros1, ros2 = " ".join(_help("ros", "node").split()), " ".join(_help("ros2", "node").split())
    assert "or the ROS param ~max_angular_velocity)" in ros1 and "-p " not in ros1
    assert "or the ROS 2 parameter -p max_angular_velocity:=VALUE)" in ros2 and "~" not in ros2
    assert "or the ROS 2 parameter -p cmd_vel_topic:=VALUE)" in ros2
    assert "ROS param" not in _help("drive")
