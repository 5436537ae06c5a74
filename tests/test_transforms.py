"""Frames -> model inputs: the depth encodings, and old runs keeping theirs."""

import numpy as np
import pytest

from fusionnav.data.transforms import InputConfig, preprocess
from fusionnav.errors import UserError


def _frames(depth_mm: list[int]) -> tuple[np.ndarray, np.ndarray]:
    depth = np.array([depth_mm], dtype=np.uint16)  # (1, W)
    return np.zeros((1, len(depth_mm), 3), dtype=np.uint8), depth


def test_nearness_makes_near_large_and_no_reading_far():
    color, depth = _frames([0, 300, 1500, 6000, 9000])
    config = InputConfig(input_hw=(1, 5), max_depth_m=6.0, depth_encoding="nearness")
    _, encoded = preprocess(color, depth, 0.001, config)
    np.testing.assert_allclose(encoded[0, 0].numpy(), [0.0, 0.95, 0.75, 0.0, 0.0], atol=1e-6)


def test_depth_encoding_is_metres_over_the_maximum():
    color, depth = _frames([0, 300, 1500, 6000, 9000])
    config = InputConfig(input_hw=(1, 5), max_depth_m=6.0, depth_encoding="depth")
    _, encoded = preprocess(color, depth, 0.001, config)
    np.testing.assert_allclose(encoded[0, 0].numpy(), [0.0, 0.05, 0.25, 1.0, 1.0], atol=1e-6)


def test_runs_saved_before_the_encoding_existed_keep_plain_depth():
    old = InputConfig.from_json({"input_hw": [45, 80], "max_depth_m": 6.0})
    assert old.depth_encoding == "depth"
    nearness = InputConfig(depth_encoding="nearness")
    assert InputConfig.from_json(nearness.to_json()) == nearness


def test_an_unknown_encoding_is_refused():
    with pytest.raises(UserError, match="depth encoding"):
        InputConfig(depth_encoding="disparity")
