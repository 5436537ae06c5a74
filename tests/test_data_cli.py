"""`fusionnav import-bag`, `data info` and `data show` as a user runs them."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from fusionnav.data.episodes import list_episodes

from ros_helpers import cli_main, write_bag


@pytest.fixture
def dataset(tmp_path):
    """Two imported bags: one ROS 1, one ROS 2 mcap with a gap in its commands."""
    write_bag(tmp_path / "corridor.bag", "ros1", frames=30)
    write_bag(tmp_path / "lane", "mcap", frames=20, commands=[*range(5), *range(12, 20)])
    assert cli_main("import-bag", tmp_path / "corridor.bag", tmp_path / "lane", "--out", tmp_path / "data") == 0
    return tmp_path / "data"


def png_size(path):
    header = path.read_bytes()[:24]
    assert header[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", header[16:24])


def test_import_bag_reports_each_bag_and_its_drops(tmp_path, capsys):
    write_bag(tmp_path / "lane", "mcap", frames=20, commands=[*range(5), *range(12, 20)])
    assert cli_main("import-bag", tmp_path / "lane", "--out", tmp_path / "data", "--environment", "lab lane") == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"checked {tmp_path / 'lane'}: 20 color (rgb8), 20 depth (16UC1, 64x48) and 13 commands")
    assert out[1] == (
        f"{tmp_path / 'lane'} -> episode lane: 17 frames written from 20 color+depth pairs; "
        "dropped 3 (3 without a command in the last 0.5 s)"
    )
    assert out[2] == f"imported 1 bags, 17 frames into {tmp_path / 'data'}"
    assert list_episodes(tmp_path / "data")[0].meta.environment == "lab lane"


def test_dry_run_reports_and_writes_nothing(tmp_path, capsys):
    write_bag(tmp_path / "run.bag", "ros1", frames=5)
    assert cli_main("import-bag", tmp_path / "run.bag", "--out", tmp_path / "data", "--dry-run") == 0
    assert "5 frames to import from 5 color+depth pairs; none dropped" in capsys.readouterr().out
    assert not (tmp_path / "data").exists()


@pytest.mark.parametrize(
    "case, message",
    [
        ("not a bag", "x.bag is not a readable ROS bag (File magic is invalid.)"),
        ("wrong type", "topic /camera/color/camera_info carries sensor_msgs/CameraInfo, but the command topic takes"),
        ("foreign out", "exists and is not a fusionnav dataset"),
    ],
)
def test_import_bag_errors_are_one_line_and_exit_2(tmp_path, capsys, case, message):
    bag = write_bag(tmp_path / "run.bag", frames=3)
    args = [bag]
    if case == "not a bag":
        args = [tmp_path / "x.bag"]
        args[0].write_text("hi")
    elif case == "wrong type":
        args += ["--cmd-vel-topic", "/camera/color/camera_info"]
    else:
        (tmp_path / "out").mkdir()
        (tmp_path / "out" / "mine.txt").write_text("keep")
    assert cli_main("import-bag", *args, "--out", tmp_path / "out") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fusionnav: error: ") and message in err[0]
    if case == "foreign out":
        assert [p.name for p in (tmp_path / "out").iterdir()] == ["mine.txt"]
    else:
        assert not (tmp_path / "out").exists()


def test_data_info_lists_episodes_sources_and_a_label_histogram(dataset, capsys):
    assert cli_main("data", "info", dataset) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[0] == f"{dataset}: 2 episodes, 47 frames, 4.8 s recorded"
    assert lines[1] == "sources: bag 2 episodes / 47 frames"
    assert lines[2].split() == [
        "#",
        "episode",
        "source",
        "environment",
        "frames",
        "duration",
        "rate",
        "size",
        "intrinsics",
    ]
    assert lines[3].split() == [
        "0",
        "corridor",
        "bag",
        "corridor",
        "30",
        "2.9",
        "s",
        "10.0",
        "Hz",
        "64x48",
        "fx",
        "50.0",
    ]
    assert lines[4].split()[:5] == ["1", "lane", "bag", "lane", "17"]
    assert "angular velocity labels (rad/s), 47 frames: mean +0.124" in out
    bars = [line for line in lines if " .. " in line]
    assert len(bars) == 11 and sum(int(line.rsplit("(", 1)[0].split()[-1]) for line in bars) == 47
    assert "linear velocity labels (m/s): min 0.100, mean 0.100, max 0.100" in out


def test_data_info_names_a_broken_episode_and_exits_1(dataset, capsys):
    (dataset / "episodes" / "lane" / "meta.json").write_text("{")
    assert cli_main("data", "info", dataset) == 1
    out = capsys.readouterr().out
    assert "1 episodes, 30 frames" in out
    assert "1 broken episodes (left out above):" in out and "lane: meta.json is invalid" in out


def test_data_info_on_something_that_is_no_dataset_is_one_clear_line(tmp_path, capsys):
    assert cli_main("data", "info", tmp_path / "nowhere") == 2
    assert capsys.readouterr().err.strip() == f"fusionnav: error: dataset {tmp_path / 'nowhere'} does not exist"


def test_data_show_draws_a_contact_sheet_png(dataset, tmp_path, capsys):
    out = tmp_path / "sheets" / "corridor.png"
    assert cli_main("data", "show", dataset, "--episode", "corridor", "--out", out, "--frames", "8") == 0
    assert capsys.readouterr().out.strip() == f"wrote {out} (corridor, 30 frames)"
    width, height = png_size(out)
    assert width > 800 and height > 400


def test_data_show_writes_an_mp4_of_every_frame(dataset, tmp_path):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "lane.mp4"
    assert cli_main("data", "show", dataset, "--episode", "1", "--out", out) == 0
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert frames == 17 and seconds == pytest.approx(1.7, abs=0.1)
    reader = imageio_ffmpeg.read_frames(str(out))
    width, height = next(reader)["size"]
    first = np.frombuffer(next(reader), np.uint8).reshape(height, width, 3)
    reader.close()
    assert first.std() > 10  # a picture, not a blank frame


@pytest.mark.parametrize(
    "args, message",
    [
        (["--episode", "7", "--out", "x.png"], "there is no episode 7: the dataset has 2 (numbered 0 to 1)"),
        (["--episode", "hall", "--out", "x.png"], "there is no episode named 'hall'; the dataset has corridor, lane"),
        (["--out", "x.gif"], "must end in .png (contact sheet) or .mp4 (video)"),
    ],
)
def test_data_show_errors_are_one_line_and_exit_2(dataset, capsys, args, message):
    assert cli_main("data", "show", dataset, *args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


@pytest.mark.parametrize(
    "command, phrases",
    [
        (["import-bag"], ["ROS 1 .bag file, a ROS 2 bag directory", "--dry-run", "--max-command-age", "--slop"]),
        (["data", "info"], ["label", "histogram"]),
        (["data", "show"], ["contact sheet", "MP4", "--episode"]),
        (
            ["ros", "record"],
            [
                "rosservice call /fusionnav_recorder/stop",
                "--idle",
                "--max-command-age",
                "killing the recorder loses nothing written",
            ],
        ),
    ],
)
def test_help_teaches_each_command(capsys, command, phrases):
    assert cli_main(*command, "--help") == 0
    text = " ".join(capsys.readouterr().out.split())
    for phrase in phrases:
        assert phrase in text
