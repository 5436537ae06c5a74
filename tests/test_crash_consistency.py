"""Outputs are finished or marked unfinished, never half-written yet complete-looking: on a full disk
(a small tmpfs) and after a kill. Readers refuse unfinished items with one line."""

import errno
import json
import shutil
import subprocess

import numpy as np
import pytest

from fusionnav.cli import main
from fusionnav.data.episodes import DatasetError, Episode, EpisodeMeta, EpisodeWriter, close_unfinished

META = EpisodeMeta(source="test", environment="e", family="f", color_shape=(30, 40, 3), depth_shape=(30, 40))


@pytest.fixture
def small_disk(tmp_path):
    """A 192 KiB tmpfs, unmounted afterwards; skipped where mounting is not permitted."""
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=192k", "tmpfs", str(disk)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({mounted.stderr.decode().strip() or 'not permitted'})")
    yield disk
    subprocess.run(["umount", "--lazy", str(disk)], check=True)  # lazy: a test's memory map may still hold it


def fill(disk, leave_bytes: int = 0) -> None:
    """Fill the disk up to `leave_bytes` of free space."""
    with open(disk / "filler", "wb") as handle:
        free = shutil.disk_usage(disk).free - leave_bytes
        handle.write(b"\0" * max(free, 0))


def one_error_line(capsys, argv) -> str:
    capsys.readouterr()
    code = main([str(a) for a in argv])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("fusionnav: error: "), lines
    return lines[0]


def test_an_episode_cut_by_a_full_disk_stays_unfinished_and_consistent(small_disk):
    (small_disk / "episodes").mkdir()
    (small_disk / "episodes" / "other").write_bytes(b"\0" * 16384)  # the space a user frees afterwards
    writer = EpisodeWriter(small_disk, "full", META)
    frames_written = 0
    with pytest.raises(OSError) as caught:
        for i in range(1000):
            writer.append(np.full((30, 40, 3), i % 256, np.uint8), np.full((30, 40), i, np.uint16), 0.1, 0.1, i * 0.2)
            frames_written += 1
    assert caught.value.errno == errno.ENOSPC
    writer.close(complete=False)  # what `with EpisodeWriter(...)` does on an error
    path = small_disk / "episodes" / "full"
    with pytest.raises(DatasetError, match="unfinished"):
        Episode(path)
    episode = Episode(path, unfinished_ok=True)  # every row that frames.csv lists has both images on disk
    assert len(episode) == frames_written
    assert (path / "color.u8").stat().st_size >= len(episode) * 30 * 40 * 3
    assert (path / "depth.u16").stat().st_size >= len(episode) * 30 * 40 * 2
    assert int(episode.depth[len(episode) - 1][0, 0]) == len(episode) - 1
    (small_disk / "episodes" / "other").unlink()
    assert close_unfinished(small_disk) == {"full": frames_written}
    assert len(Episode(path)) == frames_written


def test_data_info_does_not_pass_a_cut_episode_as_a_good_one(tmp_path, capsys):
    for name, frames in (("a", 3), ("b", 2)):
        writer = EpisodeWriter(tmp_path, name, META)
        for i in range(frames):
            writer.append(np.zeros((30, 40, 3), np.uint8), np.zeros((30, 40), np.uint16), 0.0, 0.1, i * 0.2)
        writer.close(complete=name == "a")  # b: the recorder was killed
    assert main(["data", "info", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert "b is unfinished" in out and "fusionnav data close" in out
    assert json.loads((tmp_path / "episodes" / "b" / "meta.json").read_text())["status"] == "recording"


def test_training_on_a_full_disk_is_one_line_and_leaves_no_finished_run(small_disk, toy_data, tiny_net, capsys):
    fill(small_disk)
    run = small_disk / "run"
    argv = ["train", "--model", "netemb", "--data", toy_data, "--out", run, "--epochs", "1", "--no-progress"]
    argv += ["--loader-workers", "0", "--input-hw", "45", "80", "--model-config", json.dumps(tiny_net), "--lr", "1e-3"]
    line = one_error_line(capsys, argv)
    assert "no space left" in line and str(small_disk) in line
    assert not (run / "model.safetensors").exists() or json.loads((run / "config.json").read_text())["status"] != (
        "complete"
    )
    assert not list(small_disk.rglob("*.tmp"))


def test_export_on_a_full_disk_is_one_line_and_writes_no_model(small_disk, tiny_run, capsys):
    pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime")
    fill(small_disk)
    line = one_error_line(capsys, ["export", tiny_run, "--no-quantize", "--out", small_disk / "m.onnx"])
    assert "no space left" in line
    assert not (small_disk / "m.onnx").exists() and not list(small_disk.glob("m.onnx*"))


def test_an_unfinished_run_is_refused_by_every_reader(tiny_run, toy_data, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, "status": "training"}))
    for argv in (
        ["evaluate", run, "--data", toy_data, "--no-progress"],
        ["export", run, "--out", tmp_path / "m.onnx"],
        ["navigate", run, "--trials", "1", "--out", tmp_path / "nav", "--no-progress"],
    ):
        assert "has not finished" in one_error_line(capsys, argv)
