"""View rays: stored per frame by the simulator, served with mirroring, an auxiliary training target."""

import json

import numpy as np
import pytest
import torch

from fusionnav.data.dataset import FrameDataset
from fusionnav.data.episodes import DatasetError, Episode, EpisodeMeta, EpisodeWriter
from fusionnav.data.in_memory import EpochBatches, PreprocessedFrames
from fusionnav.data.synthetic import SYNTHETIC_RAYS, write_synthetic_dataset
from fusionnav.data.transforms import InputConfig
from fusionnav.train.config import TrainConfig
from fusionnav.train.trainer import train_model

TOY_SIZES = {"trunk_channels": [8, 16, 16, 16], "embed_dim": 32, "head_dims": [32, 16]}


@pytest.fixture(scope="module")
def ray_data(tmp_path_factory):
    return write_synthetic_dataset(
        tmp_path_factory.mktemp("rays") / "data", episodes=6, frames_per_episode=40, view_rays=True
    )


def _names(root):
    return sorted(p.name for p in (root / "episodes").iterdir())


def _meta(view_rays=None):
    return EpisodeMeta(
        source="test", environment="e", family="f", color_shape=(4, 6, 3), depth_shape=(4, 6), view_rays=view_rays
    )


def test_an_episode_keeps_its_view_rays_frame_for_frame(tmp_path):
    rays = np.arange(6, dtype=np.float32).reshape(2, 3)
    with EpisodeWriter(tmp_path, "e1", _meta({"count": 3, "half_angle_deg": 30, "range_m": 6})) as writer:
        for i in range(2):
            writer.append(np.zeros((4, 6, 3), np.uint8), np.zeros((4, 6), np.uint16), 0.1 * i, 0.1, 0.2 * i, rays[i])
    episode = Episode(tmp_path / "episodes" / "e1")
    np.testing.assert_array_equal(episode.view_rays_m, rays)
    assert episode.meta.view_rays == {"count": 3, "half_angle_deg": 30.0, "range_m": 6.0}


def test_the_writer_refuses_missing_misshapen_or_undeclared_rays(tmp_path):
    frame = np.zeros((4, 6, 3), np.uint8), np.zeros((4, 6), np.uint16)
    with EpisodeWriter(tmp_path, "declared", _meta({"count": 3, "half_angle_deg": 30, "range_m": 6})) as writer:
        for bad in (None, np.zeros(4, np.float32), np.array([1.0, np.nan, 2.0])):
            with pytest.raises(DatasetError, match="needs 3 finite view-ray distances"):
                writer.append(*frame, 0.0, 0.1, 0.0, bad)
        assert writer.num_frames == 0
    with EpisodeWriter(tmp_path, "undeclared", _meta()) as writer:
        with pytest.raises(DatasetError, match="declares no view_rays"):
            writer.append(*frame, 0.0, 0.1, 0.0, np.zeros(3, np.float32))


def test_an_episode_whose_meta_declares_impossible_rays_is_refused(tmp_path):
    with EpisodeWriter(tmp_path, "e1", _meta({"count": 3, "half_angle_deg": 30, "range_m": 6})) as writer:
        writer.append(np.zeros((4, 6, 3), np.uint8), np.zeros((4, 6), np.uint16), 0.0, 0.1, 0.0, np.ones(3))
    meta_path = tmp_path / "episodes" / "e1" / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["view_rays"]["range_m"] = -1
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="meta.json is invalid"):
        Episode(tmp_path / "episodes" / "e1")


def test_mirrored_samples_carry_their_rays_reversed_streamed_and_from_memory(ray_data):
    names = _names(ray_data)
    plain = FrameDataset(ray_data, names, InputConfig((45, 80)), view_rays=True)
    mirrored = FrameDataset(ray_data, names, InputConfig((45, 80)), mirror_probability=1.0, view_rays=True)
    assert plain.view_rays.shape == (240, SYNTHETIC_RAYS["count"]) and plain.view_rays.max() <= 1.0
    frames = PreprocessedFrames.from_dataset(plain)
    for index in (0, 57, 239):
        color, depth, label, rays = plain[index]
        assert torch.equal(rays, torch.from_numpy(plain.view_rays[index]))
        m_color, _, m_label, m_rays = mirrored[index]
        assert m_label == -label and torch.equal(m_color, color.flip(-1)) and torch.equal(m_rays, rays.flip(-1))
        assert all(torch.equal(a, b) for a, b in zip(frames[index], plain[index]))
    batches = EpochBatches(len(frames), 64, shuffle=True, seed=3, mirror_probability=0.5)
    for plan in batches:
        _, _, _, rays = frames[plan]
        stored = frames.view_rays[plan.indices]
        expected = torch.where(plan.mirrored[:, None], stored.flip(-1), stored)
        assert torch.equal(rays, expected)
        assert plan.mirrored.any() and (~plan.mirrored).any()


def test_the_ray_target_needs_rays_in_every_episode(tmp_path):
    data = write_synthetic_dataset(tmp_path / "plain", episodes=3, frames_per_episode=5)
    with pytest.raises(DatasetError, match="3 episode\\(s\\) have no view rays"):
        FrameDataset(data, _names(data), InputConfig((45, 80)), view_rays=True)


def _config(data, out, weight):
    return TrainConfig(
        model="netemb",
        data_dir=str(data),
        out_dir=str(out),
        model_overrides=TOY_SIZES,
        input_hw=(45, 80),
        lr=3e-3,
        batch_size=16,
        max_epochs=6,
        early_stopping_patience=99,
        view_ray_weight=weight,
        num_workers=0,
        threads=1,
        progress=False,
    )


def test_training_with_the_ray_target_learns_the_rays_and_saves_a_plain_net(ray_data, tmp_path):
    from fusionnav.policy import load_policy

    run = train_model(_config(ray_data, tmp_path / "rays", 1.0))
    config = json.loads((run / "config.json").read_text())
    val = FrameDataset(ray_data, config["data"]["split"]["val"], InputConfig((45, 80)), view_rays=True)
    ray_variance = float(val.view_rays.var(axis=0).mean())  # the MSE of predicting each ray's mean
    assert config["training"]["view_ray_weight"] == 1.0
    assert config["view_ray_loss"]["val"] < 0.5 * ray_variance, (config["view_ray_loss"], ray_variance)
    policy = load_policy(run)  # the saved weights are the net's alone: no ray head to load
    color, depth = np.zeros((45, 80, 3), np.uint8), np.full((45, 80), 2000, np.uint16)
    assert np.isfinite(policy(color, depth))
    plain = train_model(_config(ray_data, tmp_path / "plain", 0.0))
    assert "view_ray_loss" not in json.loads((plain / "config.json").read_text())
    from safetensors.torch import load_file

    with_rays, without = load_file(run / "model.safetensors"), load_file(plain / "model.safetensors")
    assert with_rays.keys() == without.keys()
    assert not all(torch.equal(with_rays[k], without[k]) for k in with_rays)


def test_train_refuses_a_negative_or_infinite_ray_weight(ray_data, tmp_path, capsys):
    from fusionnav.cli import main

    for weight in ("-1", "inf"):
        assert (
            main(
                [
                    "train",
                    "--model",
                    "netemb",
                    "--data",
                    str(ray_data),
                    "--out",
                    str(tmp_path / weight),
                    "--view-ray-weight",
                    weight,
                    "--no-progress",
                ]
            )
            == 2
        )
        assert capsys.readouterr().err.strip().startswith("fusionnav: error: --view-ray-weight must be")


def test_recorded_episodes_hold_the_view_rays_of_their_poses(tmp_path):
    from fusionnav.sim.camera import CameraParams
    from fusionnav.sim.record import VIEW_RAYS, record_dataset

    record_dataset(
        tmp_path / "data",
        "known",
        1,
        0,
        world={"length_m": [3.2, 3.2], "turns": [0, 0]},
        camera=CameraParams(width=32, height=18),
        progress=False,
    )
    episode = Episode(next((tmp_path / "data" / "episodes").iterdir()))
    assert episode.meta.view_rays == VIEW_RAYS
    rays = np.asarray(episode.view_rays_m)
    assert rays.shape == (len(episode), VIEW_RAYS["count"])
    assert (rays >= 0).all() and (rays <= VIEW_RAYS["range_m"]).all()
    assert rays[0].max() > 2.0  # at the start the corridor ahead is clear for metres
