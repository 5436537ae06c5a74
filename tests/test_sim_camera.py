"""The simulated D415: rendered depth against true distances, and each sensor trait on its own."""

import math

import numpy as np
import pytest

from fusionnav.data.inputs import InputConfig, preprocess_numpy
from fusionnav.errors import UserError
from fusionnav.sim.camera import CameraParams, SensorModel, SensorParams
from fusionnav.sim.scene import SceneRenderer
from fusionnav.sim.world_params import START_OFFSET_M, world_params
from fusionnav.sim.worlds import generate_world

EMPTY_CORRIDOR = {
    "length_m": "6",
    "width_m": "1.6",
    "turns": "0",
    "obstacle_density_per_m": "0",
    "start_heading_jitter_deg": "0",
    "start_lateral_jitter_m": "0",
}


@pytest.fixture(scope="module")
def level_view():
    """Colour and depth (metres) from the start of an empty straight 6 m corridor, camera level."""
    world = generate_world("known", 1, world_params("known", EMPTY_CORRIDOR))
    camera = CameraParams(width=64, height=36, pitch_down_deg=0.0)
    with SceneRenderer(world, camera) as renderer:
        color, depth = renderer.render(world.start, 0.0)
    return world, camera, color, depth


def test_rendered_depth_of_the_end_wall_is_its_true_distance(level_view):
    world, camera, _, depth = level_view
    # The wall at the corridor's end is perpendicular to the optical axis: every pixel on it has the
    # same z-depth, the distance from the lens to the wall.
    true_distance = world.length_m - START_OFFSET_M - camera.forward_m
    centre = depth[camera.height // 2 - 2 : camera.height // 2 + 2, camera.width // 2 - 2 : camera.width // 2 + 2]
    assert np.allclose(centre, true_distance, atol=0.005)


def test_rendered_depth_of_the_floor_follows_the_camera_height(level_view):
    _, camera, _, depth = level_view
    fy = 0.5 * camera.height / math.tan(math.radians(camera.vertical_fov_deg) / 2)
    for row in (camera.height - 1, camera.height - 4):
        below_axis = row - (camera.height - 1) / 2  # pixels below the optical centre
        expected = camera.height_m * fy / below_axis
        assert depth[row, camera.width // 2] == pytest.approx(expected, rel=0.01)


def test_ideal_sensor_only_quantizes_depth_to_millimetres(level_view):
    _, camera, color, depth = level_view
    sensor = SensorModel(SensorParams.ideal(), camera.width, camera.height, np.random.default_rng(0))
    depth_mm = sensor.depth(depth)
    assert depth_mm.dtype == np.uint16
    assert np.abs(depth_mm.astype(np.float64) - depth * 1000).max() <= 0.5 + 1e-3
    assert np.array_equal(sensor.color(color), color)


def test_colour_view_shows_walls_floor_and_ceiling(level_view):
    _, _, color, _ = level_view
    assert color.dtype == np.uint8 and color.shape == (36, 64, 3)
    assert color.std() > 5  # not a blank frame
    assert not np.array_equal(color[2], color[-2])  # ceiling and floor look different


def _sensor(**changes) -> SensorModel:
    params = SensorParams(**{**SensorParams.ideal().__dict__, **changes})
    return SensorModel(params, 200, 100, np.random.default_rng(1))


def test_depth_outside_the_range_reads_zero():
    depth = np.full((100, 200), 3.0, dtype=np.float32)
    depth[:, :50], depth[:, 150:] = 0.2, 7.0
    out = _sensor(min_range_m=0.3, max_range_m=6.0).depth(depth)
    assert (out[:, :50] == 0).all() and (out[:, 150:] == 0).all() and (out[:, 50:150] == 3000).all()


def test_depth_noise_grows_with_distance_squared():
    sensor = _sensor(depth_noise_per_m2=0.0025)
    errors = {}
    for z in (1.0, 4.0):
        out = sensor.depth(np.full((100, 200), z, dtype=np.float32)).astype(np.float64) / 1000
        errors[z] = (out - z).std()
    assert errors[1.0] == pytest.approx(0.0025, rel=0.2)
    assert errors[4.0] == pytest.approx(0.0025 * 16, rel=0.2)


def test_holes_appear_on_the_far_side_of_depth_edges_only():
    depth = np.full((100, 200), 4.0, dtype=np.float32)
    depth[:, 100:] = 1.0  # a near surface on the right; the background pixel just left of it is occluded
    out = _sensor(edge_hole_probability=0.6).depth(depth)
    holes = out == 0
    assert 0.4 < holes[:, 99].mean() < 0.8
    assert not holes[:, :99].any() and not holes[:, 100:].any()
    assert not (_sensor(edge_hole_probability=0.0).depth(depth) == 0).any()


def test_colour_exposure_and_noise():
    rgb = np.full((100, 200, 3), 100, dtype=np.uint8)
    brighter = _sensor(exposure_range=(1.2, 1.2)).color(rgb)
    assert (brighter == 120).all()
    noisy = _sensor(color_noise_std=4.0).color(rgb).astype(np.float64)
    assert noisy.std() == pytest.approx(4.0, rel=0.15) and abs(noisy.mean() - 100) < 0.5
    jitter = _sensor(exposure_jitter=0.05)
    assert len({int(jitter.color(rgb)[0, 0, 0]) for _ in range(10)}) > 1


def test_camera_geometry_is_d415_like_and_checked():
    camera = CameraParams()
    assert (camera.width, camera.height) == (424, 240)
    assert camera.horizontal_fov_deg == pytest.approx(68.6, abs=0.5)
    intrinsics = camera.intrinsics()
    assert intrinsics.fy == pytest.approx(120 / math.tan(math.radians(21)))
    with pytest.raises(UserError, match="resolution"):
        CameraParams(width=4, height=3)
    with pytest.raises(UserError, match="depth range"):
        SensorParams(min_range_m=2.0, max_range_m=1.0)


@pytest.mark.parametrize("pitch_down_deg", [10.0, 30.0])
def test_the_floor_is_seen_from_as_far_ahead_as_the_tilt_says(pitch_down_deg):
    world = generate_world("known", 1, world_params("known", EMPTY_CORRIDOR))
    camera = CameraParams(width=64, height=36, pitch_down_deg=pitch_down_deg)
    with SceneRenderer(world, camera) as renderer:
        _, depth = renderer.render(world.start, 0.0)
    # the bottom row's centre pixel: its ray's angle below the optical axis, then below the horizon
    fy = 0.5 * camera.height / math.tan(math.radians(camera.vertical_fov_deg) / 2)
    off_axis = math.atan(((camera.height - 1) - (camera.height - 1) / 2) / fy)
    ray_m = depth[-1, camera.width // 2] / math.cos(off_axis)  # z-depth to distance along the ray
    ahead_m = ray_m * math.cos(math.radians(pitch_down_deg) + off_axis)
    # the pixel centre looks half a pixel above the image's lower edge, so a little further ahead
    assert camera.floor_seen_from_m() == pytest.approx(ahead_m, rel=0.05)
    assert camera.floor_seen_from_m() < ahead_m
    assert CameraParams(pitch_down_deg=-30).floor_seen_from_m() == math.inf
    assert CameraParams(vertical_fov_deg=120, pitch_down_deg=60).floor_seen_from_m() == 0.0  # looks behind


@pytest.mark.parametrize("pitch_down_deg", [10.0, 30.0])
def test_the_floor_encoding_takes_out_the_rendered_floor_and_keeps_what_stands_on_it(pitch_down_deg):
    params = world_params("known", {**EMPTY_CORRIDOR, "obstacle_density_per_m": "0.45", "obstacle_kinds": "box"})
    seed = next(s for s in range(50) if generate_world("known", s, params).obstacles)
    world = generate_world("known", seed, params)
    camera = CameraParams(width=160, height=90, pitch_down_deg=pitch_down_deg)
    with SceneRenderer(world, camera) as renderer:
        _, depth = renderer.render(world.start, 0.0)
    depth_mm = np.round(np.asarray(depth) * 1000).astype(np.uint16)
    config = InputConfig((45, 80), 6.0, "floor", "nearest", camera.floor_cut_rows_m(45, 6.0))
    encoded = preprocess_numpy(np.zeros((90, 160, 3), np.uint8), depth_mm, 0.001, config)[1][0]
    picked = depth_mm[::2, ::2] / 1000.0  # the pixels nearest resizing reads
    # where the truth is floor (a flat floor's depth on that row, to 1 cm) the input reads nothing
    drop = math.sin(math.radians(pitch_down_deg)) + (np.arange(0, 90, 2) - 44.5) / camera.intrinsics().fy * math.cos(
        math.radians(pitch_down_deg)
    )
    floor_m = np.where(drop > 0, camera.height_m / np.maximum(drop, 1e-9), np.inf)[:, None]
    on_floor = np.abs(picked - floor_m) < 0.01
    assert on_floor.mean() > 0.2 and (encoded[on_floor] == 0).all()
    # walls and the box stand up from it: every reading well above the floor keeps its nearness
    standing = (picked > 0) & (picked < 0.8 * floor_m) & (picked < 6.0)
    assert standing.mean() > 0.03
    np.testing.assert_allclose(encoded[standing], 1 - picked[standing] / 6.0, atol=1e-4)
