"""The recorder's episode logic, driven directly with stand-in messages (no ROS needed)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from fusionnav.data.episodes import DatasetError, Episode, list_episodes
from fusionnav.ros.images import color_image_fields, depth_image_fields
from fusionnav.ros.pairing import Command
from fusionnav.ros.recording import EpisodeRecorder, RecorderConfig

from ros_helpers import command_for, index_from_color, index_from_depth, synthetic_frame


def stamped(fields: dict, t: float):
    return SimpleNamespace(
        header=SimpleNamespace(stamp=SimpleNamespace(secs=int(t), nsecs=round(t % 1 * 1e9))), **fields
    )


def frame_msgs(index: int, t: float, color_encoding="rgb8", depth_size=None):
    rgb, depth_mm = synthetic_frame(index)
    if depth_size:
        depth_mm = np.zeros(depth_size, np.uint16)
    return (stamped(color_image_fields(rgb, color_encoding), t), stamped(depth_image_fields(depth_mm), t))


def command(index: int, t: float) -> Command:
    angular, linear = command_for(index)
    return Command(t, angular, linear)


@pytest.fixture
def said():
    return []


@pytest.fixture
def recorder(tmp_path, said):
    return EpisodeRecorder(RecorderConfig(out=tmp_path / "data", max_command_age_s=0.3), say=said.append)


def test_frames_are_written_only_while_an_episode_records(recorder, tmp_path):
    recorder.on_command(command(0, 0.99))
    recorder.on_pair(*frame_msgs(0, 1.0), received_s=1.0)  # not recording yet
    name = recorder.start()
    assert not (tmp_path / "data" / "episodes" / name).exists()  # appears with its first frame
    for i in range(1, 4):
        recorder.on_command(command(i, i - 0.01))
        recorder.on_pair(*frame_msgs(i, float(i)), received_s=float(i))
    summary = recorder.stop()
    assert summary.written and summary.counts.written == 3
    recorder.on_pair(*frame_msgs(9, 9.0), received_s=9.0)  # stopped again
    episode = Episode(tmp_path / "data" / "episodes" / name)
    assert [index_from_depth(episode.depth[i]) for i in range(3)] == [1, 2, 3]
    assert [index_from_color(episode.color[i]) for i in range(3)] == [1, 2, 3]
    assert list(episode.angular_velocity_radps) == pytest.approx([0.01, 0.02, 0.03])
    assert list(episode.timestamps_s) == [1.0, 2.0, 3.0]
    assert episode.meta.source == "ros" and episode.meta.extra["encodings"] == {"color": "rgb8", "depth": "16UC1"}


def test_pairs_without_a_fresh_command_are_dropped_and_counted(recorder):
    recorder.start()
    recorder.on_pair(*frame_msgs(0, 1.0), received_s=1.0)  # no command at all yet
    recorder.on_command(command(1, 1.0))
    recorder.on_pair(*frame_msgs(1, 1.29), received_s=1.29)  # 0.29 s old: fresh
    recorder.on_pair(*frame_msgs(2, 1.31), received_s=1.31)  # too old
    counts = recorder.stop().counts
    assert (counts.pairs, counts.written, counts.stale_command) == (3, 1, 2)


def test_unaligned_depth_is_dropped_counted_and_explained_once(recorder, said):
    recorder.start()
    recorder.on_command(command(0, 1.0))
    for t in (1.0, 1.1):
        recorder.on_pair(*frame_msgs(0, t, depth_size=(24, 32)), received_s=t)
    summary = recorder.stop()
    assert summary.counts.size_mismatch == 2 and not summary.written
    warnings = [line for line in said if "record depth aligned" in line]
    assert len(warnings) == 1 and "depth images are 32x24 but color images are 64x48" in warnings[0]
    assert "nothing recorded" in said[-1]


def test_undecodable_images_are_dropped_and_counted(recorder, said):
    recorder.start()
    recorder.on_command(command(0, 1.0))
    color, depth = frame_msgs(0, 1.0)
    color.encoding = "yuv422"
    recorder.on_pair(color, depth, received_s=1.0)
    assert recorder.stop().counts.unreadable == 1
    assert any("'yuv422' is not supported" in line for line in said)


def test_camera_info_sets_the_next_episodes_intrinsics(recorder, tmp_path):
    recorder.on_camera_info(SimpleNamespace(width=64, height=48, K=[50.0, 0, 31.5, 0, 50.0, 23.5, 0, 0, 1]))
    name = recorder.start()
    recorder.on_command(command(0, 1.0))
    recorder.on_pair(*frame_msgs(0, 1.0), received_s=1.0)
    recorder.stop()
    assert Episode(tmp_path / "data" / "episodes" / name).meta.intrinsics.fx == 50.0


def test_episode_names_never_collide(recorder, tmp_path):
    names = []
    for _ in range(3):
        names.append(recorder.start())
        recorder.on_command(command(0, 1.0))
        recorder.on_pair(*frame_msgs(0, 1.0), received_s=1.0)
        recorder.stop()
    assert len(set(names)) == 3
    assert len(list_episodes(tmp_path / "data")) == 3


def test_an_output_directory_that_is_not_a_dataset_is_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match="is not a fusionnav dataset"):
        EpisodeRecorder(RecorderConfig(out=tmp_path))
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]
