"""`train --depth-encoding floor`: the cuts come from the data's camera, and a bad mount is one line."""

import json

import numpy as np
import pytest

from fusionnav.cli import main
from fusionnav.data.episodes import list_episodes
from fusionnav.data.inputs import floor_cut_rows_m
from fusionnav.policy import load_policy


def _train(toy_data, out, tiny_net, *extra):
    return main(
        [
            "train",
            "--model",
            "netemb",
            "--data",
            str(toy_data),
            "--out",
            str(out),
            "--input-hw",
            "45",
            "80",
            "--model-config",
            json.dumps(tiny_net),
            "--epochs",
            "1",
            "--no-progress",
            *extra,
        ]
    )


def test_a_floor_run_stores_the_cuts_of_its_datas_camera_and_drives_with_them(toy_data, tiny_net, tmp_path):
    run = tmp_path / "run"
    mount = ["--camera-height-m", "0.4", "--camera-pitch-deg", "10"]
    assert _train(toy_data, run, tiny_net, "--depth-encoding", "floor", *mount) == 0
    meta = list_episodes(toy_data)[0].meta
    expected = floor_cut_rows_m(45, meta.color_shape[0], meta.intrinsics.fy, meta.intrinsics.cy, 0.4, 10.0, 6.0)
    stored = json.loads((run / "config.json").read_text())["input"]
    assert stored["depth_encoding"] == "floor" and stored["floor_cut_m"] == pytest.approx(list(expected))
    policy = load_policy(run)
    assert policy.input_config.floor_cut_m == pytest.approx(expected)
    height, width = meta.color_shape[:2]
    assert np.isfinite(policy(np.zeros((height, width, 3), np.uint8), np.full((height, width), 1500, np.uint16)))


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--depth-encoding", "floor"], "pass --camera-height-m and --camera-pitch-deg"),  # toy data: no sim mount
        (["--depth-encoding", "floor", "--camera-height-m", "0.01", "--camera-pitch-deg", "10"], "--camera-height-m"),
        (["--camera-pitch-deg", "10"], "are for --depth-encoding floor"),
    ],
)
def test_a_floor_encoding_without_a_mount_is_one_line(extra, message, toy_data, tiny_net, tmp_path, capsys):
    assert _train(toy_data, tmp_path / "run", tiny_net, *extra) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert not (tmp_path / "run").exists()


def test_reproduce_trains_floor_runs_with_the_cuts_of_its_recording_camera(tmp_path):
    from fusionnav.reproduce.pipeline import Study
    from fusionnav.reproduce.profiles import resolve_profile
    from fusionnav.sim.camera import CameraParams

    profile = resolve_profile("quick", ["train.depth_encoding=floor", "record.camera_pitch_deg=20"])
    config = Study(profile, tmp_path).train_config("netemb", tmp_path / "run")
    height, width = profile.record.camera_hw
    camera = CameraParams(width=width, height=height, pitch_down_deg=20.0)
    assert config.validate().input_config().floor_cut_m == camera.floor_cut_rows_m(profile.nets.input_hw[0], 6.0)
    assert resolve_profile("quick").train.depth_encoding != "floor"
