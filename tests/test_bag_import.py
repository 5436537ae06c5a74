"""import-bag as a library: bags of every kind written with rosbags, and every way a bag can be bad."""

from __future__ import annotations

import numpy as np
import pytest

from fusionnav.data.episodes import DatasetError, EpisodeWriter, list_episodes
from fusionnav.errors import UserError
from fusionnav.ros import bags as bags_module
from fusionnav.ros.bags import ImportOptions, episode_name_for, import_bags, scan_bag
from fusionnav.ros.topics import CameraTopics

from ros_helpers import command_for, index_from_color, index_from_depth, write_bag


def bag_path(tmp_path, kind, name="run"):
    return tmp_path / (f"{name}.bag" if kind == "ros1" else name)


def assert_labels_match_images(episode, tolerance=0):
    """Every frame's label is the command sent for that very frame (indices are in the pixels)."""
    for i in range(len(episode)):
        index = index_from_depth(episode.depth[i])
        assert abs(index_from_color(episode.color[i]) - index) <= tolerance
        assert (episode.angular_velocity_radps[i], episode.linear_velocity_mps[i]) == pytest.approx(command_for(index))


def snapshot(root):
    return sorted((str(p.relative_to(root)), p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*"))


@pytest.mark.parametrize(
    "kind, color_encoding, depth_encoding, compressed",
    [
        ("ros1", "rgb8", "16UC1", False),
        ("ros1", "bgr8", "32FC1", False),
        ("sqlite3", "bgr8", "16UC1", False),
        ("sqlite3", "rgb8", "32FC1", True),
        ("mcap", "rgb8", "16UC1", True),
        ("mcap", "bgr8", "32FC1", False),
    ],
)
def test_each_bag_kind_and_encoding_imports_with_labels_matching_images(
    tmp_path, kind, color_encoding, depth_encoding, compressed
):
    bag = write_bag(
        bag_path(tmp_path, kind),
        kind,
        frames=12,
        color_encoding=color_encoding,
        depth_encoding=depth_encoding,
        compressed_color=compressed,
    )
    [(scan, name, counts)] = import_bags([bag], tmp_path / "data", progress=False)
    assert (name, counts.written, counts.dropped) == ("run", 12, 0)
    [episode] = list_episodes(tmp_path / "data")
    assert len(episode) == 12
    assert_labels_match_images(episode, tolerance=0)
    assert episode.meta.source == "bag" and episode.meta.color_shape == (48, 64, 3)
    intr = episode.meta.intrinsics
    assert (intr.fx, intr.fy, intr.cx, intr.cy, intr.width, intr.height) == (50.0, 50.0, 31.5, 23.5, 64, 48)
    assert episode.meta.extra["bag"] == str(bag.resolve())
    assert np.diff(episode.timestamps_s) == pytest.approx(np.full(11, 0.1), abs=1e-5)
    assert episode.depth[0][-1, 0] == 0  # invalid depth stays 0, in 16UC1 and 32FC1 alike


def test_a_ros2_storage_file_imports_on_its_own(tmp_path):
    bag = write_bag(tmp_path / "run", "mcap", frames=5)
    [(_, name, counts)] = import_bags([next(bag.glob("*.mcap"))], tmp_path / "data", progress=False)
    assert counts.written == 5


def test_twist_stamped_commands_label_frames(tmp_path):
    bag = write_bag(tmp_path / "run.bag", "ros1", frames=6, command_type="geometry_msgs/msg/TwistStamped")
    import_bags([bag], tmp_path / "data", progress=False)
    assert_labels_match_images(list_episodes(tmp_path / "data")[0])


def test_frames_whose_latest_command_is_too_old_are_dropped_and_counted(tmp_path):
    # commands for frames 0-4 and 10-19; frames are 0.1 s apart, commands 10 ms ahead of their frame
    bag = write_bag(tmp_path / "run.bag", "ros1", frames=20, commands=[*range(5), *range(10, 20)])
    [(_, _, counts)] = import_bags([bag], tmp_path / "data", ImportOptions(max_command_age_s=0.25), progress=False)
    assert (counts.pairs, counts.written, counts.stale_command) == (20, 17, 3)
    episode = list_episodes(tmp_path / "data")[0]
    frames = [index_from_depth(episode.depth[i]) for i in range(len(episode))]
    assert frames == [0, 1, 2, 3, 4, 5, 6, *range(10, 20)]  # 7, 8, 9: last command older than 0.25 s
    assert episode.angular_velocity_radps[5] == pytest.approx(command_for(4)[0])  # 5 and 6 keep command 4
    assert episode.angular_velocity_radps[6] == pytest.approx(command_for(4)[0])


def test_unreadable_messages_are_counted_and_their_frames_skipped(tmp_path):
    bag = write_bag(tmp_path / "run.bag", "ros1", frames=10, garbage_color=(2, 3), short_depth=(7,))
    scan = scan_bag(bag)
    assert (scan.counts.unreadable, len(scan.frames)) == (3, 7)
    assert "3 unreadable" in scan.describe()
    import_bags([bag], tmp_path / "data", progress=False)
    assert_labels_match_images(list_episodes(tmp_path / "data")[0])


def test_approximate_stamps_pair_within_the_slop(tmp_path):
    bag = write_bag(tmp_path / "run.bag", "ros1", frames=8, depth_delay_s=0.015)
    assert len(scan_bag(bag, ImportOptions(slop_s=0.02)).frames) == 8
    with pytest.raises(
        UserError,
        match=r"no color image on /camera/color/image_raw has a depth image on "
        r"/camera/aligned_depth_to_color/image_raw within --slop 0.01 s "
        r"\(typically 15 ms apart\); raise --slop",
    ):
        scan_bag(bag, ImportOptions(slop_s=0.01))


def test_a_bag_whose_frames_all_lack_a_fresh_command_says_so(tmp_path):
    bag = write_bag(tmp_path / "run.bag", "ros1", frames=10, commands=[0])
    with pytest.raises(
        UserError,
        match=r"none of the 10 color\+depth pairs has a command on /cmd_vel in the "
        r"0.005 s before it .*raise --max-command-age",
    ):
        scan_bag(bag, ImportOptions(max_command_age_s=0.005))


@pytest.mark.parametrize(
    "write, topics, message",
    [
        (
            dict(),
            CameraTopics(color="/camera/rgb/image_raw"),
            r"has no messages on the color topic /camera/rgb/image_raw; it holds /camera/aligned_depth_to_color/image_raw "
            r"\(sensor_msgs/msg/Image, 4\), /camera/color/camera_info \(sensor_msgs/msg/CameraInfo, 4\), "
            r"/camera/color/image_raw \(sensor_msgs/msg/Image, 4\), /cmd_vel \(geometry_msgs/msg/Twist, 4\); "
            r"pass --color-topic",
        ),
        (
            dict(commands=False),
            CameraTopics(),
            r"has no messages on the command topic /cmd_vel; it holds .*pass --cmd-vel-topic",
        ),
        (
            dict(),
            CameraTopics(command="/camera/color/image_raw"),
            r"topic /camera/color/image_raw carries sensor_msgs/Image, but the command topic takes geometry_msgs/Twist",
        ),
        (
            dict(),
            CameraTopics(depth="/cmd_vel"),
            r"topic /cmd_vel carries geometry_msgs/Twist, but the depth topic takes",
        ),
        (
            dict(depth_size=(24, 32)),
            CameraTopics(),
            r"depth images are 32x24 but color images are 64x48; record depth aligned",
        ),
        (
            dict(garbage_color=range(4)),
            CameraTopics(),
            r"none of the 4 images on /camera/color/image_raw could be read",
        ),
    ],
)
def test_a_bag_that_gives_no_frames_reports_what_it_holds(tmp_path, write, topics, message):
    bag = write_bag(tmp_path / "run.bag", "ros1", frames=4, **write)
    with pytest.raises(UserError, match=message):
        import_bags([bag], tmp_path / "data", ImportOptions(topics=topics), progress=False)
    assert not (tmp_path / "data").exists()


def test_a_missing_camera_info_topic_only_costs_the_intrinsics(tmp_path):
    bag = write_bag(tmp_path / "run.bag", "ros1", frames=3, camera_info=False)
    scan = scan_bag(bag)
    assert scan.intrinsics is None and len(scan.frames) == 3
    assert "no intrinsics (no usable camera_info on /camera/color/camera_info)" in scan.describe()


def test_files_that_are_not_bags_are_refused_clearly(tmp_path):
    good = write_bag(tmp_path / "good.bag", "ros1", frames=4)
    (tmp_path / "notes.bag").write_text("not a bag")
    (tmp_path / "notes.txt").write_text("not a bag")
    (tmp_path / "cut.bag").write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    (tmp_path / "folder").mkdir()
    (tmp_path / "live.bag.active").write_bytes(b"")
    mcap = write_bag(tmp_path / "m", "mcap", frames=4)
    mcap_file = next(mcap.glob("*.mcap"))
    mcap_file.write_bytes(mcap_file.read_bytes()[:-300])
    cases = {
        "notes.bag": r"notes.bag is not a readable ROS bag \(File magic is invalid.\)",
        "notes.txt": r"notes.txt is not a ROS bag: pass a ROS 1 .bag file, a ROS 2 bag directory, or a .db3/.mcap file",
        "cut.bag": r"cut.bag is not a readable ROS bag \(.*damaged.*\); "
        r"if it was cut short, 'rosbag reindex' may recover it",
        "folder": r"folder is a directory but not a ROS 2 bag \(it has no metadata.yaml\)",
        "live.bag.active": r"live.bag.active is an unfinished recording",
        "m": r"/m is not a readable ROS bag",
        "absent.bag": r"absent.bag does not exist",
    }
    for name, message in cases.items():
        with pytest.raises(UserError, match=message):
            scan_bag(tmp_path / name)


@pytest.mark.parametrize(
    "name, content, message",
    [
        ("holiday.jpg", "\xff\xd8", "exists and is not a fusionnav dataset"),
        (
            "dataset.json",
            '{"format": "lerobot", "version": 2}',
            "is not a fusionnav dataset \\(dataset.json format is 'lerobot'\\)",
        ),
        ("dataset.json", '{"format": "fusionnav-episodes", "version": 99}', "uses dataset format version 99"),
    ],
)
def test_an_output_directory_holding_something_else_is_refused_and_untouched(tmp_path, name, content, message):
    bag = write_bag(tmp_path / "run.bag", "ros1", frames=3)
    out = tmp_path / "out"
    out.mkdir()
    (out / name).write_text(content)
    before = snapshot(out)
    with pytest.raises(DatasetError, match=message):
        import_bags([bag], out, progress=False)
    assert snapshot(out) == before


def test_importing_a_bag_again_is_refused_and_leaves_the_dataset_as_it_was(tmp_path):
    bag = write_bag(tmp_path / "run.bag", "ros1", frames=3)
    import_bags([bag], tmp_path / "data", progress=False)
    before = snapshot(tmp_path / "data")
    with pytest.raises(DatasetError, match=r"already holds episode run \(imported before\?\); pass --prefix"):
        import_bags([bag], tmp_path / "data", progress=False)
    assert snapshot(tmp_path / "data") == before
    import_bags([bag], tmp_path / "data", prefix="again-", progress=False)
    assert [e.name for e in list_episodes(tmp_path / "data")] == ["again-run", "run"]


def test_one_bad_bag_means_no_bag_is_written(tmp_path):
    good = write_bag(tmp_path / "a.bag", "ros1", frames=3)
    bad = write_bag(tmp_path / "b.bag", "ros1", frames=3, commands=False)
    with pytest.raises(UserError, match="b.bag has no messages on the command topic"):
        import_bags([good, bad], tmp_path / "data", progress=False)
    assert not (tmp_path / "data").exists()


def test_bags_that_would_share_an_episode_name_are_refused(tmp_path):
    (tmp_path / "x").mkdir()
    first = write_bag(tmp_path / "run.bag", "ros1", frames=3)
    second = write_bag(tmp_path / "x" / "run.bag", "ros1", frames=3)
    with pytest.raises(UserError, match="several bags would become the same episode run"):
        import_bags([first, second], tmp_path / "data", progress=False)


def test_an_interrupted_import_leaves_no_partial_episode(tmp_path, monkeypatch):
    bag = write_bag(tmp_path / "run.bag", "ros1", frames=10)
    real_append = EpisodeWriter.append

    def append_then_interrupt(self, *args):
        if self.num_frames == 4:
            raise KeyboardInterrupt
        real_append(self, *args)

    monkeypatch.setattr(bags_module.EpisodeWriter, "append", append_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        import_bags([bag], tmp_path / "data", progress=False)
    assert sorted(p.name for p in (tmp_path / "data").iterdir()) == ["dataset.json", "episodes"]
    assert list((tmp_path / "data" / "episodes").iterdir()) == []
    monkeypatch.undo()
    import_bags([bag], tmp_path / "data", progress=False)  # and the bag imports cleanly afterwards
    assert len(list_episodes(tmp_path / "data")[0]) == 10


def test_episode_names_come_from_the_bag_name():
    assert episode_name_for("runs/lab 2024-05-01.bag") == "lab_2024-05-01"
    assert episode_name_for("runs/rosbag2_x/rosbag2_x_0.mcap", prefix="lab-") == "lab-rosbag2_x_0"
