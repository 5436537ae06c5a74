import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from fusionnav.cli import main
from fusionnav.data.episodes import (
    DatasetError,
    Episode,
    EpisodeMeta,
    EpisodeWriter,
    close_unfinished,
    init_dataset,
    list_episodes,
)
from fusionnav.data.synthetic import write_synthetic_dataset

META = EpisodeMeta(source="test", environment="bench", family="synthetic", color_shape=(6, 8, 3), depth_shape=(6, 8))


def _frame(i):
    color = np.full((6, 8, 3), i, dtype=np.uint8)
    depth = np.full((6, 8), 1000 + i, dtype=np.uint16)
    return color, depth


def test_written_frames_read_back_exactly(tmp_path):
    with EpisodeWriter(tmp_path, "ep-0", META) as writer:
        for i in range(5):
            writer.append(*_frame(i), angular_velocity_radps=0.1 * i, linear_velocity_mps=0.1, timestamp_s=0.2 * i)
    episode = Episode(tmp_path / "episodes" / "ep-0")
    assert len(episode) == 5
    assert episode.color[3].tolist() == _frame(3)[0].tolist()
    assert int(episode.depth[4][0, 0]) == 1004
    np.testing.assert_allclose(episode.angular_velocity_radps, [0, 0.1, 0.2, 0.3, 0.4])
    assert episode.meta.family == "synthetic" and episode.duration_s == pytest.approx(0.8)


def test_killed_recording_is_refused_until_closed_with_every_flushed_frame(tmp_path):
    script = textwrap.dedent(f"""
        import numpy as np, sys, time
        from fusionnav.data.episodes import EpisodeMeta, EpisodeWriter
        meta = EpisodeMeta(source="test", environment="e", family="f", color_shape=(6, 8, 3), depth_shape=(6, 8))
        writer = EpisodeWriter({str(tmp_path)!r}, "killed", meta)
        for i in range(1000000):
            writer.append(np.full((6, 8, 3), i % 256, np.uint8), np.zeros((6, 8), np.uint16), 0.5, 0.1, i * 0.2)
            if i == 20:
                print("ready", flush=True)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    with pytest.raises(DatasetError, match="killed is unfinished.*fusionnav data close"):
        Episode(tmp_path / "episodes" / "killed")
    assert list(close_unfinished(tmp_path)) == ["killed"]
    episode = Episode(tmp_path / "episodes" / "killed")
    assert len(episode) > 20 and episode.meta.frames == len(episode)
    assert int(episode.color[len(episode) - 1][0, 0, 0]) == (len(episode) - 1) % 256


def test_writer_refuses_wrong_shape_and_nan_label(tmp_path):
    with EpisodeWriter(tmp_path, "ep", META) as writer:
        with pytest.raises(DatasetError, match="color frame is"):
            writer.append(np.zeros((5, 8, 3), np.uint8), np.zeros((6, 8), np.uint16), 0.0, 0.1, 0.0)
        with pytest.raises(DatasetError, match="non-finite"):
            writer.append(*_frame(0), angular_velocity_radps=float("nan"), linear_velocity_mps=0.1, timestamp_s=0)


def test_truncated_color_file_names_the_episode(tmp_path):
    with EpisodeWriter(tmp_path, "short", META) as writer:
        for i in range(4):
            writer.append(*_frame(i), angular_velocity_radps=0.0, linear_velocity_mps=0.1, timestamp_s=i)
    color = tmp_path / "episodes" / "short" / "color.u8"
    color.write_bytes(color.read_bytes()[: 6 * 8 * 3 * 2])
    with pytest.raises(DatasetError, match="short.*color.u8 holds 2 frames.*lists 4"):
        list_episodes(tmp_path)


def test_nan_label_on_disk_is_reported(tmp_path):
    with EpisodeWriter(tmp_path, "nan", META) as writer:
        writer.append(*_frame(0), angular_velocity_radps=0.0, linear_velocity_mps=0.1, timestamp_s=0)
        writer.append(*_frame(1), angular_velocity_radps=0.0, linear_velocity_mps=0.1, timestamp_s=1)
    frames = tmp_path / "episodes" / "nan" / "frames.csv"
    frames.write_text(frames.read_text().replace("1.000000,0,", "1.000000,nan,"))
    with pytest.raises(DatasetError, match="nan: frame 1 has a NaN"):
        list_episodes(tmp_path)


def test_missing_file_and_missing_dataset_are_clear(tmp_path):
    with pytest.raises(DatasetError, match="does not exist"):
        list_episodes(tmp_path / "nowhere")
    with EpisodeWriter(tmp_path, "ep", META) as writer:
        writer.append(*_frame(0), angular_velocity_radps=0.0, linear_velocity_mps=0.1, timestamp_s=0)
    (tmp_path / "episodes" / "ep" / "depth.u16").unlink()
    with pytest.raises(DatasetError, match="ep: depth.u16 is missing"):
        list_episodes(tmp_path)


def test_empty_dataset_is_refused(tmp_path):
    init_dataset(tmp_path)
    with pytest.raises(DatasetError, match="holds no frames"):
        list_episodes(tmp_path)


def test_foreign_directory_is_not_taken_for_a_dataset(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match="not a fusionnav dataset"):
        init_dataset(tmp_path)


def test_corrupt_episode_makes_train_exit_non_zero_with_one_line(tmp_path, capsys):
    data = write_synthetic_dataset(tmp_path / "data", episodes=3, frames_per_episode=5)
    (data / "episodes" / "toy-001" / "meta.json").write_text("{not json")
    code = main(["train", "--model", "netemb", "--data", str(data), "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "toy-001" in err[0] and "meta.json is invalid" in err[0]
    assert not (tmp_path / "run").exists()


def test_a_row_cut_mid_number_is_not_taken_for_a_committed_frame(tmp_path):
    writer = EpisodeWriter(tmp_path, "cut", META)
    for i in range(3):
        writer.append(*_frame(i), angular_velocity_radps=0.05, linear_velocity_mps=0.1, timestamp_s=i)
    writer.close(complete=False)  # as a kill leaves it
    frames = tmp_path / "episodes" / "cut" / "frames.csv"
    frames.write_text(frames.read_text()[:-2])  # "...,0.05,0.1\n" cut to "...,0.05,0."
    episode = Episode(tmp_path / "episodes" / "cut", unfinished_ok=True)
    assert len(episode) == 2 and episode.linear_velocity_mps.tolist() == [0.1, 0.1]
    assert close_unfinished(tmp_path) == {"cut": 2}
    assert len(Episode(tmp_path / "episodes" / "cut")) == 2


def test_an_episode_without_frames_is_left_out_with_a_warning(tmp_path, caplog):
    write_synthetic_dataset(tmp_path, episodes=1, frames_per_episode=3, height=6, width=8)
    EpisodeWriter(tmp_path, "empty", META).close()
    assert [e.name for e in list_episodes(tmp_path)] == ["toy-000"]
    assert "1 episode(s) hold no frames and are left out: empty" in caplog.text
