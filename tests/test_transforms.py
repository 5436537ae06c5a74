"""Frames -> model inputs: the depth encodings, and old runs keeping theirs."""

import numpy as np
import pytest

from fusionnav.data.inputs import DEPTH_ENCODINGS, INVERSE_DEPTH_HALF, floor_cut_rows_m, preprocess_numpy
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


def test_inverse_depth_spends_its_range_near_the_lens_and_reads_no_reading_as_far():
    color, depth = _frames([0, 300, 480, 1000, 6000, 9000])
    config = InputConfig(input_hw=(1, 6), max_depth_m=6.0, depth_encoding="inverse")
    _, encoded = preprocess(color, depth, 0.001, config)
    k = INVERSE_DEPTH_HALF  # k / (metres / 6 + k); beyond the maximum reads as the maximum
    expected = [0.0, *(k / (m / 6 + k) for m in (0.3, 0.48, 1.0, 6.0, 6.0))]
    np.testing.assert_allclose(encoded[0, 0].numpy(), expected, atol=1e-6)
    assert encoded[0, 0, 2] == pytest.approx(0.5, abs=1e-6)  # 0.48 m (k x 6 m) reads 0.5, as the docs say


def test_floor_cuts_follow_the_pinhole_geometry_of_the_mount():
    # a level camera 0.4 m up, fy 10 px, rows 0-4 with the optical axis on row 2: rows 3 and 4 look
    # 5.7 and 11.3 degrees down (tan 0.1 and 0.2), rows 0-2 at or above the horizon see no floor
    cuts = floor_cut_rows_m(5, 5, 10.0, 2.0, 0.4, 0.0, 6.0)
    np.testing.assert_allclose(cuts, [6.0, 6.0, 6.0, 0.37 / 0.1, 0.37 / 0.2], rtol=1e-6)  # 0.4 - 0.03 clearance
    tilted = floor_cut_rows_m(5, 5, 10.0, 2.0, 0.4, 30.0, 6.0)
    assert tilted[2] == pytest.approx(0.37 / np.sin(np.radians(30)))  # the optical axis meets the floor
    # the closest reading of a two-row bin is its lower row's, where the floor is nearest
    assert (
        floor_cut_rows_m(2, 4, 10.0, 1.5, 0.4, 20.0, 6.0, "closest")
        == floor_cut_rows_m(4, 4, 10.0, 1.5, 0.4, 20.0, 6.0)[1::2]
    )
    with pytest.raises(UserError, match="floor clearance"):
        floor_cut_rows_m(5, 5, 10.0, 2.0, 0.02, 0.0, 6.0)


def test_floor_encoding_reads_what_lies_beyond_its_rows_cut_as_no_reading():
    color, depth = _frames([0, 500, 1900, 2100, 7000])
    config = InputConfig(input_hw=(1, 5), max_depth_m=6.0, depth_encoding="floor", floor_cut_m=(2.0,))
    for run in (preprocess, preprocess_numpy):
        encoded = np.asarray(run(color, depth, 0.001, config)[1])
        np.testing.assert_allclose(encoded[0, 0], [0.0, 1 - 0.5 / 6, 1 - 1.9 / 6, 0.0, 0.0], atol=1e-6)
    assert InputConfig.from_json(config.to_json()) == config
    assert InputConfig.from_json({"input_hw": [45, 80], "max_depth_m": 6.0}).floor_cut_m == ()
    with pytest.raises(UserError, match="one positive floor cut per input row"):
        InputConfig(input_hw=(2, 5), depth_encoding="floor", floor_cut_m=(2.0,))
    with pytest.raises(UserError, match="floor_cut_m is for depth encoding 'floor'"):
        InputConfig(input_hw=(1, 5), depth_encoding="nearness", floor_cut_m=(2.0,))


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


def test_closest_resize_keeps_a_thin_leg_and_the_nearest_reading_of_each_block():
    depth = np.full((4, 8), 3000, dtype=np.uint16)
    depth[:, 5] = 800  # a leg one pixel wide, which nearest resizing (even columns) drops
    depth[0:2, 0:2] = 0  # a block with no reading at all
    depth[2, 2], depth[3, 3] = 0, 2500  # a hole and a nearer reading in one block
    color = np.zeros((4, 8, 3), dtype=np.uint8)
    expected = np.array([[0.0, 3.0, 0.8, 3.0], [3.0, 2.5, 0.8, 3.0]]) / 6.0
    for run in (preprocess, preprocess_numpy):
        closest = np.asarray(run(color, depth, 0.001, InputConfig(input_hw=(2, 4), depth_resize="closest"))[1])
        np.testing.assert_allclose(closest[0], expected, atol=1e-6)
        nearest = np.asarray(run(color, depth, 0.001, InputConfig(input_hw=(2, 4)))[1])
        assert not np.isclose(nearest[0], 0.8 / 6.0).any()  # the leg is gone


def test_runs_saved_before_the_resize_existed_keep_nearest_and_unknown_ones_are_refused():
    assert InputConfig.from_json({"input_hw": [45, 80], "max_depth_m": 6.0}).depth_resize == "nearest"
    closest = InputConfig(depth_resize="closest")
    assert InputConfig.from_json(closest.to_json()) == closest
    with pytest.raises(UserError, match="depth resize"):
        InputConfig(depth_resize="bilinear")


def test_an_unknown_encoding_is_refused():
    with pytest.raises(UserError, match="depth encoding"):
        InputConfig(depth_encoding="disparity")


@pytest.mark.parametrize("resize", ["nearest", "closest"])
@pytest.mark.parametrize("encoding", DEPTH_ENCODINGS)
@pytest.mark.parametrize(
    "frame_hw, input_hw",
    [
        ((45, 80), (45, 80)),
        ((45, 80), (20, 32)),
        ((45, 80), (15, 20)),
        ((37, 53), (20, 32)),
        ((360, 640), (90, 160)),
        ((20, 32), (45, 80)),
    ],
)
def test_numpy_preprocessing_equals_the_torch_preprocessing(frame_hw, input_hw, encoding, resize, input_config):
    rng = np.random.default_rng(1)
    color = rng.integers(0, 256, (*frame_hw, 3), dtype=np.uint8)
    depth = rng.integers(0, 9000, frame_hw, dtype=np.uint16)
    depth[::5] = 0  # no readings
    config = input_config(input_hw, encoding, resize, frame_hw[0])
    color_np, depth_np = preprocess_numpy(color, depth, 0.001, config)
    color_t, depth_t = preprocess(color, depth, 0.001, config)
    assert color_np.dtype == depth_np.dtype == np.float32
    assert color_np.shape == (3, *input_hw) and depth_np.shape == (1, *input_hw)
    np.testing.assert_allclose(color_np, color_t.numpy(), atol=1e-6)
    np.testing.assert_array_equal(depth_np == 0, depth_t.numpy() == 0)  # the same pixels picked
    np.testing.assert_allclose(depth_np, depth_t.numpy(), atol=1e-6)


def test_numpy_preprocessing_refuses_unaligned_frames():
    with pytest.raises(UserError, match="depth must be aligned to color"):
        preprocess_numpy(np.zeros((45, 80, 3), np.uint8), np.zeros((44, 80), np.uint16), 0.001, InputConfig())
