"""Shared fixtures: a small learnable dataset, a tiny net config that trains in seconds, one tiny trained run.

Tests take them as fixtures; no test module imports another (or this one)."""

import math

import pytest

from fusionnav.data.inputs import InputConfig, floor_cut_rows_m
from fusionnav.data.synthetic import write_synthetic_dataset
from fusionnav.train.config import TrainConfig

# Test files that hold a real-time deadline (a node's rate, a watchdog's stop within a period, a
# recorder's frame ages): `realtime` marks their tests, and scripts/test.sh runs them alone after the
# others, which run one worker per core and would make them miss deadlines that a robot's CPU keeps.
REALTIME_FILES = {
    "test_bag_rosbag_record.py",
    "test_no_orphans.py",
    "test_robot_drive.py",
    "test_robot_loop.py",
    "test_robot_serial.py",
    "test_robot_watchdog.py",
    "test_ros2.py",
    "test_ros_live_recorder.py",
    "test_ros_node.py",
    "test_sim_loop.py",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.name in REALTIME_FILES:
            item.add_marker(pytest.mark.realtime)


TINY_NET = {"trunk_channels": [8, 16, 16, 16], "embed_dim": 32, "head_dims": [32, 16]}


def tiny_train_config(data_dir, out_dir, **overrides) -> TrainConfig:
    values = dict(
        model="netemb",
        data_dir=str(data_dir),
        out_dir=str(out_dir),
        input_hw=(45, 80),
        model_overrides=dict(TINY_NET),
        lr=1e-3,
        batch_size=32,
        max_epochs=12,
        num_workers=0,
        threads=1,
        progress=False,
    )
    values.update(overrides)
    return TrainConfig(**values)


@pytest.fixture(scope="session")
def tiny_config():
    """`tiny_config(data_dir, out_dir, **overrides)`: a TrainConfig of a tiny net that trains in seconds."""
    return tiny_train_config


@pytest.fixture(scope="session")
def tiny_net():
    """The tiny net's sizes, as `--model-config` takes them."""
    return dict(TINY_NET)


@pytest.fixture(scope="session")
def toy_data(tmp_path_factory):
    return write_synthetic_dataset(tmp_path_factory.mktemp("toy") / "data", episodes=8, frames_per_episode=50)


@pytest.fixture(scope="session")
def tiny_run(toy_data, tmp_path_factory):
    """One tiny NetEmb trained for one epoch on `toy_data`, shared by every test that only needs a trained net."""
    pytest.importorskip("torch")
    from fusionnav.train.trainer import train_model

    return train_model(tiny_train_config(toy_data, tmp_path_factory.mktemp("tiny-run") / "run", max_epochs=1))


@pytest.fixture(scope="session")
def input_config():
    """`input_config(input_hw, encoding, resize="nearest", frame_h=None)`: an InputConfig, with the floor cuts
    of a 0.4 m camera tilted 10 degrees (42 degrees of vertical view) where the encoding is "floor"."""

    def make(input_hw, encoding, resize="nearest", frame_h=None):
        cuts = ()
        if encoding == "floor":
            frame_h = frame_h or input_hw[0]
            fy = 0.5 * frame_h / math.tan(math.radians(21))
            cuts = floor_cut_rows_m(input_hw[0], frame_h, fy, (frame_h - 1) / 2, 0.4, 10.0, 6.0, resize)
        return InputConfig(input_hw=input_hw, depth_encoding=encoding, depth_resize=resize, floor_cut_m=cuts)

    return make
