"""Procedural worlds: seeded, distinct families, always passable, parameters checked."""

import dataclasses

import numpy as np
import pytest

from fusionnav.errors import UserError
from fusionnav.sim import worlds
from fusionnav.sim.geometry import Box, Capsule, Circle, ShapeSet, segments_cross
from fusionnav.sim.obstacles import Obstacle
from fusionnav.sim.planning import plan_world
from fusionnav.sim.world_params import FAMILY_DEFAULTS, parse_overrides, world_params
from fusionnav.sim.worlds import generate_world

ROBOT_RADIUS = 0.18


def test_the_same_seed_gives_the_same_world_and_another_seed_another():
    a, b, c = generate_world("known", 7), generate_world("known", 7), generate_world("known", 8)
    assert np.array_equal(a.centerline, b.centerline) and a.obstacles == b.obstacles and a.start == b.start
    assert not np.array_equal(a.centerline, c.centerline) or a.obstacles != c.obstacles
    assert not np.array_equal(generate_world("unknown", 7).centerline, a.centerline)


def test_families_share_no_obstacle_shape_and_differ_in_layout_and_style():
    known, unknown = FAMILY_DEFAULTS["known"], FAMILY_DEFAULTS["unknown"]
    assert not set(known.obstacle_kinds) & set(unknown.obstacle_kinds)
    assert known.width_m[0] > unknown.width_m[1] - 0.05  # lab lanes are narrower
    assert known.turn_angle_deg == (90.0, 90.0) and unknown.turn_angle_deg[1] < 90
    seen = {"known": set(), "unknown": set()}
    for family in seen:
        for seed in range(12):
            world = generate_world(family, seed)
            seen[family] |= {o.kind for o in world.obstacles}
            assert world.appearance.style == ("office" if family == "known" else "lab")
    assert seen["known"] and seen["unknown"] and not seen["known"] & seen["unknown"]


@pytest.mark.parametrize("family", ["known", "unknown"])
def test_every_generated_world_has_a_route_that_keeps_the_disc_off_everything(family):
    for seed in range(15):
        world = generate_world(family, seed)
        plan = world.plan(ROBOT_RADIUS)
        assert plan.passable and len(plan.route) > 10
        clearance = world.planning_shapes.distance(plan.route)
        assert clearance.min() > ROBOT_RADIUS, f"seed {seed}"
        (gx0, gy0), (gx1, gy1) = world.goal
        assert (
            any(segments_cross(p, q, (gx0, gy0), (gx1, gy1)) for p, q in zip(plan.route[:-1], plan.route[1:]))
            or np.dot(plan.route[-1] - np.mean(world.goal, axis=0), world.goal_direction) >= 0
        )


def _with_box(world, box: Box):
    """A copy of the world with one more (invisible) box obstacle."""
    return dataclasses.replace(world, obstacles=world.obstacles + [Obstacle("box", [box], [])], _plans={})


def _blocked(world):
    """The same world with a box across the whole corridor halfway along."""
    mid = len(world.centerline) // 2
    a, b = world.centerline[mid - 1], world.centerline[mid]
    centre, direction = (a + b) / 2, (b - a) / np.linalg.norm(b - a)
    return _with_box(
        world,
        Box(
            float(centre[0]),
            float(centre[1]),
            0.2,
            world.width_m / 2 + 0.1,
            float(np.arctan2(direction[1], direction[0])),
        ),
    )


def test_the_passability_check_rejects_a_corridor_blocked_wall_to_wall():
    world = generate_world("known", 3)
    assert plan_world(world, ROBOT_RADIUS).passable
    assert not plan_world(_blocked(world), ROBOT_RADIUS).passable


def test_a_gap_narrower_than_the_disc_is_not_passable_but_a_wider_one_is():
    world = generate_world("known", 5, world_params("known", {"obstacle_density_per_m": 0, "turns": 0}))
    mid_x, mid_y = world.centerline.mean(axis=0)
    for gap, passable in ((2 * ROBOT_RADIUS - 0.02, False), (2 * ROBOT_RADIUS + 0.12, True)):
        block_half = (world.width_m - gap) / 2  # a box from the left wall leaving `gap` free on the right
        box = Box(float(mid_x), float(mid_y + world.width_m / 2 - block_half), 0.2, block_half)
        assert plan_world(_with_box(world, box), ROBOT_RADIUS).passable is passable


def test_a_draw_without_a_passable_route_is_redrawn(monkeypatch):
    real_draw = worlds._draw_world
    calls = []

    def draw_blocked_first(rng, family, seed, params):
        world = real_draw(rng, family, seed, params)
        calls.append(world)
        return _blocked(world) if len(calls) == 1 else world

    monkeypatch.setattr(worlds, "_draw_world", draw_blocked_first)
    world = generate_world("known", 11)
    assert len(calls) == 2 and world is calls[1] and world.attempts == 2 and world.plan().passable


def test_impossible_world_parameters_are_refused_with_the_parameter_named():
    with pytest.raises(UserError, match="width_m"):
        world_params("known", {"width_m": "0.3"})
    with pytest.raises(UserError, match="length_m"):
        world_params("unknown", {"length_m": "2", "turns": "1"})
    with pytest.raises(UserError, match="unknown world parameter 'colour'"):
        world_params("known", {"colour": "red"})
    with pytest.raises(UserError, match="range"):
        world_params("known", {"width_m": "2,1"})
    with pytest.raises(UserError, match="obstacle kind 'piano'"):
        world_params("known", {"obstacle_kinds": "box,piano"})
    with pytest.raises(UserError, match="family 'kitchen'"):
        world_params("kitchen")
    with pytest.raises(UserError, match="KEY=VALUE"):
        parse_overrides(["length_m"])


def test_parameters_shape_the_worlds_drawn():
    params = world_params(
        "known", parse_overrides(["length_m=6", "width_m=1.5", "obstacle_density_per_m=0", "turns=0"])
    )
    world = generate_world("known", 2, params)
    assert world.length_m == pytest.approx(6.0) and world.width_m == pytest.approx(1.5)
    assert not world.obstacles and not world.walkers and len(world.centerline) == 2
    dense = world_params("known", {"obstacle_density_per_m": 1.0, "obstacle_spacing_m": 1.0})
    assert sum(len(generate_world("known", s, dense).obstacles) for s in range(5)) > sum(
        len(generate_world("known", s).obstacles) for s in range(5)
    )


def test_walkers_move_to_and_fro_inside_their_sweep():
    params = world_params("known", {"walker_fraction": 1.0, "obstacle_density_per_m": 0.5})
    world = next(w for w in (generate_world("known", s, params) for s in range(10)) if w.walkers)
    walker = world.walkers[0]
    positions = np.array([walker.position(t) for t in np.linspace(0, 30, 301)])
    sweep = ShapeSet([Capsule(*walker.a, *walker.b, 0.0)])
    assert np.all(sweep.distance(positions) < 1e-9)
    assert np.ptp(positions, axis=0).max() > 0.2


def test_signed_distance_to_shapes():
    shapes = ShapeSet([Box(0, 0, 1.0, 0.5, 0.0), Circle(5, 0, 1.0)])
    assert shapes.distance_at(2.0, 0.0) == pytest.approx(1.0)
    assert shapes.distance_at(0.0, 0.0) == pytest.approx(-0.5)
    assert shapes.distance_at(5.0, 3.0) == pytest.approx(2.0)
    rotated = ShapeSet([Box(0, 0, 1.0, 0.1, np.pi / 2)])
    assert rotated.distance_at(0.0, 1.5) == pytest.approx(0.5)


def test_the_fast_clearance_check_agrees_with_the_exact_distance():
    world = generate_world("known", 0)  # has walkers
    rng = np.random.default_rng(0)
    xmin, ymin, xmax, ymax = world.bounds(margin_m=0.0)
    for x, y, t in zip(rng.uniform(xmin, xmax, 400), rng.uniform(ymin, ymax, 400), rng.uniform(0, 60, 400)):
        exact = world.clearance(x, y, t)
        for needed in (0.18, 0.24, 0.5):
            assert world.is_clear(x, y, t, needed) == (exact >= needed)
