"""The demonstrator: reaches the goal, drives like a teleoperator, injects noise without crashing."""

import dataclasses

import numpy as np
import pytest

from fusionnav.errors import UserError
from fusionnav.robot.kinematics import Pose
from fusionnav.sim.demonstrator import Demonstrator, DemonstratorParams
from fusionnav.sim.geometry import Box
from fusionnav.sim.obstacles import Obstacle
from fusionnav.sim.record import RecordSettings, drive_demonstrator
from fusionnav.sim.robot import GOAL, RUNNING, RobotParams, SimulatedRobot, time_limit_s
from fusionnav.sim.world_params import world_params
from fusionnav.sim.worlds import generate_world

ROBOT = RobotParams()
RATES = set(DemonstratorParams().turn_rates_radps)


@pytest.mark.parametrize("steering", ["route", "progress"])
@pytest.mark.parametrize("family", ["known", "unknown"])
def test_demonstrator_reaches_the_goal_in_every_world_without_noise(family, steering):
    for seed in range(12):
        world = generate_world(family, 1_000_000 + seed)
        robot = SimulatedRobot(world, ROBOT, time_limit_s(world, ROBOT))
        demonstrator = Demonstrator(world, DemonstratorParams(steering=steering), ROBOT)
        while robot.status == RUNNING:
            label, executed = demonstrator.step(robot.pose, robot.time_s)
            assert label == executed
            robot.step(executed)
        assert robot.status == GOAL, f"{family} seed {seed}"


@pytest.mark.parametrize("family", ["known", "unknown"])
def test_noise_injection_perturbs_what_is_driven_but_labels_stay_the_demonstrators(family):
    settings = RecordSettings(family, world_params(family), demonstrator=DemonstratorParams(noise_probability=0.08))
    perturbed, outcomes = [], []
    for seed in range(8):
        world = generate_world(family, seed)
        run = drive_demonstrator(world, settings, seed)
        outcomes.append(run.outcome)
        assert set(run.labels_radps) <= RATES
        clean = Demonstrator(world, DemonstratorParams(), ROBOT)  # the labels are its decisions, one step late
        assert run.labels_radps[1:] == [clean.decide(pose) for pose in run.poses[:-1]]
        perturbed.append(run.perturbed_fraction)
    assert outcomes.count(GOAL) == len(outcomes)
    assert 0.05 < np.mean(perturbed) < 0.6


def test_commands_come_from_a_few_discrete_rates_and_react_one_step_late():
    world = generate_world("known", 4)
    demonstrator = Demonstrator(world, DemonstratorParams(reaction_delay_s=0.2), ROBOT)
    robot = SimulatedRobot(world, ROBOT, time_limit_s(world, ROBOT))
    decisions, labels = [], []
    while robot.status == RUNNING:
        decisions.append(demonstrator.decide(robot.pose))
        label, executed = demonstrator.step(robot.pose, robot.time_s)
        labels.append(label)
        robot.step(executed)
    assert labels[0] == 0.0 and labels[1:] == decisions[:-1]
    assert set(labels) <= RATES and len(set(labels)) >= 3


def _straight_corridor(**overrides: str):
    """An empty straight 1.6 m corridor, the robot starting on its centreline and heading along it."""
    settings = {
        "turns": "0",
        "obstacle_density_per_m": "0",
        "start_heading_jitter_deg": "0",
        "start_lateral_jitter_m": "0",
        "width_m": "1.6",
    }
    return generate_world("known", 0, world_params("known", {**settings, **overrides}))


def _with_box_ahead(empty, side_m: float):
    """The corridor with one box 1.5 m ahead of the start, centred `side_m` left of the centreline; and the box."""
    x, y, _ = empty.start
    box = Box(x + 1.5, y + side_m, 0.25, 0.4)
    return dataclasses.replace(empty, obstacles=[Obstacle("box", [box], [])], _plans={}), box


@pytest.mark.parametrize("steering", ["route", "free_space", "progress"])
@pytest.mark.parametrize("side, expected_sign", [(+1, -1), (-1, +1)])
def test_demonstrator_turns_toward_the_free_side_of_an_obstacle_ahead(side, expected_sign, steering):
    world, _ = _with_box_ahead(_straight_corridor(), side * 0.4)  # covers the left (+1) or right (-1) half
    demonstrator = Demonstrator(world, DemonstratorParams(reaction_delay_s=0.0, steering=steering), ROBOT)
    robot = SimulatedRobot(world, ROBOT, time_limit_s(world, ROBOT))
    first_turn = 0.0
    while robot.status == RUNNING and first_turn == 0.0:
        first_turn, executed = demonstrator.step(robot.pose, robot.time_s)
        robot.step(executed)
    assert np.sign(first_turn) == expected_sign


def test_view_rays_stop_where_the_disc_would_touch_the_wall_ahead():
    world = _straight_corridor(length_m="6")
    view = DemonstratorParams(view_range_m=8.0, view_margin_m=0.0)
    bearings, free = Demonstrator(world, view, ROBOT).free_distances(world.start)
    ahead = world.length_m - 0.5 - ROBOT.radius_m  # the start lies 0.5 m along; the end wall faces the centreline end
    assert abs(free[len(free) // 2] - ahead) < 0.12
    assert free[0] < free[len(free) // 2] and free[-1] < free[len(free) // 2]  # the side walls cut the outer rays
    np.testing.assert_allclose(free, free[::-1], atol=0.09)  # centred in a straight corridor: symmetric


def test_an_unknown_steering_or_a_bad_view_setting_is_refused():
    with pytest.raises(UserError, match="steering"):
        DemonstratorParams(steering="teleport")
    with pytest.raises(UserError, match="view"):
        DemonstratorParams(steering="free_space", view_rays=1)


def test_an_obstacle_shadow_holds_the_route_off_centre_past_the_obstacle_and_blocks_nothing():
    world, box = _with_box_ahead(_straight_corridor(length_m="7"), 0.4)  # on the left half
    plain, shadowed = world.plan(ROBOT.radius_m), world.plan(ROBOT.radius_m, obstacle_shadow_m=1.0)
    np.testing.assert_array_equal(plain.clearance, shadowed.clearance)
    assert plain.passable and shadowed.passable
    y_centre = world.start.y_m

    def offset_at(plan, x_m):  # how far right of the centreline the route runs at x
        return y_centre - plan.route[np.argmin(np.abs(plan.route[:, 0] - x_m)), 1]

    behind = box.cx + box.half_x + 0.6  # 0.6 m past the box's far edge
    assert offset_at(plain, box.cx) > 0.2 and offset_at(shadowed, box.cx) > 0.2  # both pass on the right
    assert offset_at(shadowed, behind) > offset_at(plain, behind) + 0.1  # only the shadowed one still holds its line
    assert abs(offset_at(shadowed, world.length_m - 0.5)) < 0.1  # and it is back in the middle by the goal


def _assert_reaches_every_goal(params: DemonstratorParams, worlds: int, **plan_settings) -> None:
    """The demonstrator with `params` reaches the goal in the first `worlds` trial worlds of each family,
    driving on the plan `plan_settings` give."""
    for family in ("known", "unknown"):
        for seed in range(worlds):
            world = generate_world(family, 1_000_000 + seed)
            robot = SimulatedRobot(world, ROBOT, time_limit_s(world, ROBOT))
            demonstrator = Demonstrator(world, params, ROBOT)
            assert demonstrator.plan is world.plan(ROBOT.radius_m, **plan_settings)
            while robot.status == RUNNING:
                robot.step(demonstrator.step(robot.pose, robot.time_s)[1])
            assert robot.status == GOAL, f"{family} seed {seed}"


def test_a_shadowed_demonstrator_reaches_the_goal_and_records_its_shadow():
    params = DemonstratorParams(obstacle_shadow_m=1.0)
    assert params.to_json()["obstacle_shadow_m"] == 1.0 and "obstacle_shadow_m" not in DemonstratorParams().to_json()
    _assert_reaches_every_goal(params, 6, obstacle_shadow_m=1.0)
    with pytest.raises(UserError, match="obstacle_shadow_m"):
        DemonstratorParams(obstacle_shadow_m=-0.5)


def test_an_obstacle_berth_passes_obstacles_wider_and_blocks_nothing():
    world, box = _with_box_ahead(_straight_corridor(length_m="7"), 0.4)  # on the left half
    plain, wide = world.plan(ROBOT.radius_m), world.plan(ROBOT.radius_m, obstacle_berth_m=0.1)
    np.testing.assert_array_equal(plain.clearance, wide.clearance)
    assert plain.passable and wide.passable
    beside = np.argmin(np.abs(plain.route[:, 0] - box.cx)), np.argmin(np.abs(wide.route[:, 0] - box.cx))
    plain_offset, wide_offset = (world.start.y_m - r.route[i, 1] for r, i in zip((plain, wide), beside))
    assert plain_offset > 0.2 and wide_offset > plain_offset + 0.03  # right of the box, nearer the right wall
    params = DemonstratorParams(obstacle_berth_m=0.1)
    assert params.to_json()["obstacle_berth_m"] == 0.1 and "obstacle_berth_m" not in DemonstratorParams().to_json()
    _assert_reaches_every_goal(params, 4, obstacle_berth_m=0.1)
    with pytest.raises(UserError, match="obstacle_berth_m"):
        DemonstratorParams(obstacle_berth_m=float("nan"))


def test_a_person_berth_passes_standing_people_wider_and_other_obstacles_as_before():
    empty = _straight_corridor(length_m="7")
    plans = {}
    for kind in ("person", "box"):
        world, box = _with_box_ahead(empty, 0.4)
        world = dataclasses.replace(world, obstacles=[Obstacle(kind, [box], [])], _plans={})
        plain, wide = world.plan(ROBOT.radius_m), world.plan(ROBOT.radius_m, person_berth_m=0.3)
        np.testing.assert_array_equal(plain.clearance, wide.clearance)  # what is passable does not change
        beside = np.argmin(np.abs(plain.route[:, 0] - box.cx)), np.argmin(np.abs(wide.route[:, 0] - box.cx))
        plans[kind] = [world.start.y_m - r.route[i, 1] for r, i in zip((plain, wide), beside)]
    assert plans["person"][0] == plans["box"][0] > 0.2  # without the berth a person is passed like a box
    assert plans["person"][1] > plans["person"][0] + 0.03 and plans["box"][1] == plans["box"][0]
    params = DemonstratorParams(person_berth_m=0.3)
    assert params.to_json()["person_berth_m"] == 0.3 and "person_berth_m" not in DemonstratorParams().to_json()
    _assert_reaches_every_goal(params, 4, person_berth_m=0.3)
    with pytest.raises(UserError, match="person_berth_m"):
        DemonstratorParams(person_berth_m=-0.1)


def test_a_demonstrator_that_sees_walkers_where_they_are_now_replans_and_reaches_the_goal():
    world = generate_world("known", 1_000_041, world_params("known", {"length_m": "5,6", "turns": "0,0"}))
    [walker] = world.walkers
    seen = DemonstratorParams(walkers="seen", person_berth_m=0.15)
    assert seen.to_json()["walkers"] == "seen" and "walkers" not in DemonstratorParams().to_json()
    demonstrator = Demonstrator(world, seen, ROBOT)
    plans = []
    plan_seen = demonstrator._plan_seen
    demonstrator._plan_seen = lambda time_s: plans.append(time_s) or plan_seen(time_s)
    robot = SimulatedRobot(world, ROBOT, time_limit_s(world, ROBOT))
    while robot.status == RUNNING:
        robot.step(demonstrator.step(robot.pose, robot.time_s)[1])
    assert robot.status == GOAL
    assert len(plans) > 10 and len(set(plans)) == len(plans)  # replanned as the walker moved, once a step at most
    # the plan sees the walker as a person standing where it is now, not the strip it sweeps
    now = walker.position(0.0)
    far_end = max((walker.a, walker.b), key=lambda end: np.hypot(end[0] - now[0], end[1] - now[1]))
    plan_now, plan_strip = demonstrator._plan_seen(0.0), world.plan(ROBOT.radius_m)
    assert plan_now.clearance_at(*now) < 0 and plan_strip.clearance_at(*now) < 0
    assert plan_strip.clearance_at(*far_end) < 0 < plan_now.clearance_at(*far_end)
    with pytest.raises(UserError, match="walker mode"):
        DemonstratorParams(walkers="blind")
    with pytest.raises(UserError, match="walker_approach_m casts from walkers' strips"):
        DemonstratorParams(walkers="seen", walker_approach_m=1.0)


def test_an_approach_puts_the_route_on_its_passing_line_earlier_and_blocks_nothing():
    world, box = _with_box_ahead(_straight_corridor(length_m="7"), 0.4)  # on the left half, 1.5 m ahead
    plain, early = world.plan(ROBOT.radius_m), world.plan(ROBOT.radius_m, approach_m=1.0)
    np.testing.assert_array_equal(plain.clearance, early.clearance)
    before = [np.argmin(np.abs(r.route[:, 0] - (box.cx - 0.9))) for r in (plain, early)]
    plain_offset, early_offset = (world.start.y_m - r.route[i, 1] for r, i in zip((plain, early), before))
    assert early_offset > plain_offset + 0.1  # 0.9 m before the box the route is further right already
    params = DemonstratorParams(approach_m=1.0)
    assert params.to_json()["approach_m"] == 1.0 and "approach_m" not in DemonstratorParams().to_json()
    _assert_reaches_every_goal(params, 4, approach_m=1.0)
    with pytest.raises(UserError, match="approach_m"):
        DemonstratorParams(approach_m=-1.0)
    with pytest.raises(UserError, match="walker_approach_m"):
        DemonstratorParams(walker_approach_m=float("nan"))


def test_a_walker_approach_moves_the_route_before_walkers_and_not_before_obstacles():
    world = generate_world("known", 1_000_041, world_params("known", {"length_m": "5,6", "turns": "0,0"}))
    [walker] = world.walkers
    plain, early = world.plan(ROBOT.radius_m), world.plan(ROBOT.radius_m, walker_approach_m=1.0)
    np.testing.assert_array_equal(plain.clearance, early.clearance)
    x_before = walker.a[0] - 0.9  # (this corridor runs along x)
    before = [np.argmin(np.abs(r.route[:, 0] - x_before)) for r in (plain, early)]
    shift = [abs(r.route[i, 1] - world.start.y_m) for r, i in zip((plain, early), before)]
    assert shift[1] > shift[0] + 0.1
    box_world, box = _with_box_ahead(_straight_corridor(length_m="7"), 0.4)
    np.testing.assert_array_equal(
        box_world.plan(ROBOT.radius_m).route, box_world.plan(ROBOT.radius_m, walker_approach_m=1.0).route
    )
    assert DemonstratorParams(walker_approach_m=1.0).to_json()["walker_approach_m"] == 1.0


def test_a_corner_lookahead_aims_closer_only_near_corners_and_reaches_every_goal():
    params = DemonstratorParams(corner_lookahead_m=0.3, corner_zone_m=1.0)
    assert DemonstratorParams.from_json(params.to_json()) == params
    assert "corner_lookahead_m" not in DemonstratorParams().to_json()
    world = next(w for w in (generate_world("known", 1_000_000 + s) for s in range(20)) if len(w.centerline) > 2)
    demonstrator = Demonstrator(world, params, ROBOT)
    corner = world.centerline[1]
    pose = Pose(corner[0] + 0.6, corner[1] + 0.6, 0.0)  # 0.85 m from the corner
    assert demonstrator.lookahead_m_at(pose) == 0.3
    assert demonstrator.lookahead_m_at(Pose(*world.centerline[0], 0.0)) == 0.5  # at the start wall, far from it
    assert Demonstrator(world, DemonstratorParams(), ROBOT).lookahead_m_at(pose) == 0.5
    _assert_reaches_every_goal(params, 6)
    for bad in ({"corner_lookahead_m": -0.1}, {"corner_zone_m": 0.0}):
        with pytest.raises(UserError, match="corner_lookahead_m"):
            DemonstratorParams(**bad)
