"""Failure analysis of closed-loop trials: each failure's class comes from the world where the trial
ended, navigate reports the classes, and --video films failed trials replayed from their seeds."""

import csv
import json
import math
from dataclasses import replace

import numpy as np
import pytest

from fusionnav.cli import main
from fusionnav.errors import UserError
from fusionnav.sim.camera import CameraParams
from fusionnav.sim.failure_videos import write_failure_videos
from fusionnav.sim.failures import (
    FAILURE_CLASSES,
    STUCK_WINDOW_S,
    check_failure_class,
    classify_failure,
    closest_approach_m,
    contact_bearing_deg,
    corridor_progress,
    failure_details,
    is_side_on,
    touched_obstacle_kind,
)
from fusionnav.sim.geometry import Box
from fusionnav.sim.obstacles import Obstacle
from fusionnav.sim.robot import RobotParams
from fusionnav.sim.seeds import TRIAL_SEED_START
from fusionnav.sim.trials import run_trials
from fusionnav.sim.world import Walker
from fusionnav.sim.world_params import world_params
from fusionnav.sim.worlds import generate_world

imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")

RADIUS = RobotParams().radius_m
TINY_CAMERA = CameraParams(width=64, height=36)
EMPTY = {"obstacle_density_per_m": "0", "start_heading_jitter_deg": "0", "start_lateral_jitter_m": "0"}
STRAIGHT_NARROW = {**EMPTY, "length_m": "4", "turns": "0", "width_m": "1.4"}


def _world(**overrides):
    return generate_world("known", TRIAL_SEED_START, world_params("known", {**EMPTY, **overrides}))


@pytest.fixture(scope="module")
def straight():
    """An empty straight corridor along +x from (0, 0), with one box and one person walking across."""
    world = _world(length_m="8", turns="0", width_m="1.6")
    box = Obstacle("box", [Box(3.0, 0.0, 0.2, 0.2)], [])
    walker = Walker((5.5, -0.5), (5.5, 0.5), speed_mps=0.25, phase=0.0, radius_m=0.25, yaw=math.pi / 2, geoms=[])
    return replace(world, obstacles=[box], walkers=[walker], _plans={})


def _ended_at(world, x, y, time_s=10.0, outcome="collision", nonfinite=0):
    """The class of a trial that drove from the start to (x, y)."""
    assert world.is_clear(x, y, time_s, RADIUS) is (outcome != "collision")  # the simulator agrees it touched
    return classify_failure(world, outcome, np.array([world.start[:2], (x, y)]), time_s, nonfinite)


def test_touching_a_wall_on_a_straight_stretch_is_wall_straight(straight):
    assert _ended_at(straight, 1.5, straight.width_m / 2 - RADIUS + 0.01) == "wall_straight"
    assert _ended_at(straight, 1.5, -straight.width_m / 2 + RADIUS - 0.01) == "wall_straight"


def test_touching_a_wall_within_a_corridor_width_of_a_90_degree_corner_is_wall_corner():
    world = _world(length_m="8", turns="1", width_m="1.6")
    corner = world.centerline[1]  # the corridor runs along +x to here, then turns left or right
    assert _ended_at(world, corner[0] + world.width_m / 2 - RADIUS + 0.01, corner[1]) == "wall_corner"
    before = corner[0] - world.width_m - 0.3  # further back along the first stretch
    assert _ended_at(world, before, corner[1] + world.width_m / 2 - RADIUS + 0.01) == "wall_straight"


def test_touching_a_wall_at_a_bend_of_a_lab_lane_is_wall_corner():
    world = generate_world("unknown", TRIAL_SEED_START, world_params("unknown", {**EMPTY, "turns": "1"}))
    bend = world.centerline[1]
    heading = world.centerline[1] - world.centerline[0]
    left = np.array([-heading[1], heading[0]]) / np.linalg.norm(heading)
    for side in (1, -1):
        x, y = bend - 0.3 * heading / np.linalg.norm(heading) + side * left * (world.width_m / 2 - RADIUS + 0.01)
        assert _ended_at(world, x, y) == "wall_corner"


def test_touching_a_standing_obstacle_is_obstacle(straight):
    assert _ended_at(straight, 3.0 - 0.2 - RADIUS + 0.01, 0.0) == "obstacle"


def test_an_obstacle_collision_names_the_kind_of_obstacle_it_touched(straight):
    stool = Obstacle("stool", [Box(6.5, 0.3, 0.25, 0.25)], [])
    world = replace(straight, obstacles=[*straight.obstacles, stool], _plans={})
    assert touched_obstacle_kind(world, 3.0 - 0.2 - RADIUS + 0.01, 0.0, "obstacle") == "box"
    assert touched_obstacle_kind(world, 6.5 - 0.25 - RADIUS + 0.01, 0.3, "obstacle") == "stool"
    assert touched_obstacle_kind(world, 1.5, 0.6, "wall_straight") is None
    assert failure_details(2, {"cone": 2, "stool": 1}) == " (2 side-on; cone 2, stool 1)"
    assert (
        failure_details(0, {"ball": 1}) == " (ball 1)"
        and failure_details(0) == ""
        and failure_details(3) == " (3 side-on)"
    )


def test_closest_approach_is_the_robots_edge_to_each_kind_of_thing_and_zero_where_it_touched(straight):
    stool = Obstacle("stool", [Box(3.0, -0.55, 0.1, 0.1)], [])
    world = replace(straight, obstacles=[*straight.obstacles, stool], _plans={})
    x = np.linspace(2.0, 4.0, 21)
    passing = np.stack([x, np.full_like(x, 0.45)], axis=1)  # left of the box (half 0.2 at y = 0), walls at +-0.8
    gaps = closest_approach_m(world, passing, np.arange(len(x)) * 0.2, RADIUS)
    assert gaps["box"] == pytest.approx(0.45 - 0.2 - RADIUS) and gaps["wall"] == pytest.approx(0.8 - 0.45 - RADIUS)
    assert gaps["stool"] == pytest.approx(0.45 + 0.45 - RADIUS)  # its near edge at y = -0.45
    assert "walker" not in gaps  # it walks across at x = 5.5: never within PASSED_WITHIN_M of this path
    into_box = np.array([[2.0, 0.0], [3.0 - 0.2 - RADIUS + 0.01, 0.0]])
    assert closest_approach_m(world, into_box, np.array([0.0, 10.0]), RADIUS)["box"] == 0.0
    walker = straight.walkers[0]
    wx, wy = walker.position(2.0)  # where the walker is at 2 s
    beside_walker = np.array([[wx - 1.0, wy], [wx - walker.radius_m - RADIUS - 0.05, wy]])
    assert closest_approach_m(straight, beside_walker, np.array([0.0, 2.0]), RADIUS)["walker"] == pytest.approx(0.05)
    empty = replace(straight, obstacles=[], walkers=[], _plans={})
    assert set(closest_approach_m(empty, passing, np.zeros(len(x)), RADIUS)) == {"wall"}


def test_touching_a_walker_is_walker_where_the_walker_was_at_that_moment(straight):
    walker = straight.walkers[0]
    t = 2.0  # it walks from (5.5, -0.5) to (5.5, 0.5) and back, 0.25 m/s
    wx, wy = walker.position(t)
    assert (wx, wy) == pytest.approx((5.5, 0.0))
    assert _ended_at(straight, wx - walker.radius_m - RADIUS + 0.01, wy, time_s=t) == "walker"
    assert straight.is_clear(wx - walker.radius_m - RADIUS + 0.01, wy, t + 2.0, RADIUS)  # gone a moment later


def test_a_collision_knows_where_it_touched_head_on_or_side_on(straight):
    x, y = 3.0 - 0.2 - RADIUS + 0.01, 0.0  # touching the box's -x face, which lies along +x
    assert contact_bearing_deg(straight, x, y, 0.0, 10.0, "obstacle") == pytest.approx(0.0, abs=0.5)
    driving_left = contact_bearing_deg(straight, x, y, math.pi / 2, 10.0, "obstacle")  # the box on its right
    assert driving_left == pytest.approx(-90.0, abs=0.5)
    assert not is_side_on(0.0, 34.0) and is_side_on(driving_left, 34.0) and not is_side_on(None, 34.0)
    wall_y = straight.width_m / 2 - RADIUS + 0.01  # the left wall (+y), driving along +x: touched at +90°
    assert contact_bearing_deg(straight, 1.5, wall_y, 0.0, 10.0, "wall_straight") == pytest.approx(90.0, abs=0.5)
    wx, wy = straight.walkers[0].position(2.0)
    assert contact_bearing_deg(straight, wx - 0.4, wy, 0.0, 2.0, "walker") == pytest.approx(0.0, abs=0.5)
    assert contact_bearing_deg(straight, 1.0, 0.0, 0.0, 10.0, "timeout") is None


def test_a_timeout_circling_near_the_start_is_stuck_and_one_still_getting_further_is_timeout(straight):
    steps = 400  # 80 s at 5 Hz
    angle = np.arange(steps + 1) * 0.2  # 1 rad/s: a circle of 0.1 m
    x0, y0 = straight.start[:2]
    circling = np.stack([x0 + 0.1 * np.sin(angle), y0 + 0.1 * (1 - np.cos(angle))], axis=1)
    assert classify_failure(straight, "timeout", circling, 80.0, 0) == "stuck"
    creeping = np.stack([x0 + 0.01 * np.arange(steps + 1), np.full(steps + 1, y0)], axis=1)  # 1.5 m per 30 s
    assert classify_failure(straight, "timeout", creeping, 80.0, 0) == "timeout"
    window = int(STUCK_WINDOW_S * 5)
    late = np.concatenate([creeping[: steps - window], circling[: window + 1] - circling[0] + creeping[steps - window]])
    assert classify_failure(straight, "timeout", late, 80.0, 0) == "stuck"  # got far, then nowhere for 30 s


def test_any_non_finite_command_makes_the_failure_nonfinite_command_and_a_goal_is_no_failure(straight):
    path = np.array([straight.start[:2], (1.5, straight.width_m / 2 - RADIUS + 0.01)])
    assert classify_failure(straight, "collision", path, 10.0, nonfinite_commands=1) == "nonfinite_command"
    assert classify_failure(straight, "timeout", path, 10.0, nonfinite_commands=3) == "nonfinite_command"
    assert classify_failure(straight, "goal", path, 10.0, nonfinite_commands=3) is None


def test_corridor_progress_runs_from_the_start_to_the_goal_line(straight):
    start, goal = np.array(straight.start[:2]), np.mean(straight.goal, axis=0)
    assert corridor_progress(straight, np.array([start])) == pytest.approx(0.0, abs=1e-9)
    assert corridor_progress(straight, np.array([start, (start + goal) / 2, start])) == pytest.approx(0.5, abs=1e-3)
    assert corridor_progress(straight, np.array([start, goal])) == pytest.approx(1.0, abs=1e-3)


def test_an_unknown_failure_class_is_refused_with_the_choices():
    assert check_failure_class("walker") == "walker"
    with pytest.raises(UserError, match="unknown failure class 'crash'; choose from wall_straight"):
        check_failure_class("crash")


class SeedSteering:
    """Turns gently left into the wall in even-seeded worlds, hard on the spot in odd ones."""

    name = "seed-steering"

    def sim_reset(self, world, robot):
        self.rate = 0.15 if world.seed % 2 == 0 else 1.0

    def sim_observe(self, pose, time_s):
        pass

    def __call__(self, color, depth, depth_scale_m=0.001):
        return self.rate


def _frames(path):
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    return meta, sum(1 for _ in reader)


def test_trials_carry_their_failure_classes_and_videos_replay_the_failed_ones(tmp_path):
    summary = run_trials(
        SeedSteering(),
        "known",
        2,
        world=STRAIGHT_NARROW,
        camera=TINY_CAMERA,
        time_limit_factor=0.05,
        out_dir=tmp_path,
        progress=False,
    )
    assert [(r.outcome, r.failure) for r in summary.results] == [("collision", "wall_straight"), ("timeout", "stuck")]
    saved = json.loads((tmp_path / "trials.json").read_text())
    assert saved["failures"] == {kind: int(kind in ("wall_straight", "stuck")) for kind in FAILURE_CLASSES}
    assert [r["failure"] for r in saved["results"]] == ["wall_straight", "stuck"]
    assert all(0 <= r["progress"] < 0.3 for r in saved["results"])
    with open(tmp_path / "trials.csv", newline="") as handle:
        assert [row["failure"] for row in csv.DictReader(handle)] == ["wall_straight", "stuck"]
    touched, stuck = saved["results"]
    assert (
        0 < touched["contact_bearing_deg"] < 90 and stuck["contact_bearing_deg"] is None
    )  # it turned left into the left wall
    assert touched["side_on"] == (touched["contact_bearing_deg"] > TINY_CAMERA.horizontal_fov_deg / 2)
    side_on = " (1 side-on)" if touched["side_on"] else ""
    assert summary.failures_line() == f"failures: 1 wall_straight{side_on}, 1 stuck"
    assert touched["closest_m"] == {"wall": 0.0} and stuck["closest_m"]["wall"] > 0  # no obstacles, no walkers here
    assert saved["closest_approach_m"] == {
        "wall": {
            "median": round(stuck["closest_m"]["wall"] / 2, 3),
            "p10": pytest.approx(0.1 * stuck["closest_m"]["wall"], abs=1e-3),
            "trials": 2,
        }
    }
    assert summary.closest_line() == f"closest approach, median of trials: wall {stuck['closest_m']['wall'] / 2:.2f} m"

    settings = dict(world=STRAIGHT_NARROW, camera=TINY_CAMERA, time_limit_factor=0.05, progress=False)
    first = write_failure_videos(SeedSteering(), summary, tmp_path / "videos", 1, **settings)
    stuck = write_failure_videos(SeedSteering(), summary, tmp_path / "videos", 5, failure="stuck", **settings)
    assert [(v.seed, v.failure, v.reproduced) for v in first + stuck] == [
        (TRIAL_SEED_START, "wall_straight", True),
        (TRIAL_SEED_START + 1, "stuck", True),
    ]
    for video, result in zip(first + stuck, summary.results):
        assert video.path == tmp_path / "videos" / f"seed-{result.seed}-{result.failure}.mp4"
        meta, frames = _frames(video.path)
        assert meta["size"] == (1280, 720) and meta["fps"] == 5
        assert frames == video.frames == len(result.path) - 1  # one per control step


def test_a_replay_that_does_not_end_as_its_trial_did_is_flagged(tmp_path):
    class ChangesItsMind(SeedSteering):
        trials = 0

        def sim_reset(self, world, robot):
            self.rate = 0.15 if self.trials == 0 else -0.15
            self.trials += 1

    summary = run_trials(ChangesItsMind(), "known", 1, world=STRAIGHT_NARROW, camera=TINY_CAMERA, progress=False)
    policy = ChangesItsMind()
    policy.trials = 1
    (video,) = write_failure_videos(
        policy, summary, tmp_path, 1, world=STRAIGHT_NARROW, camera=TINY_CAMERA, progress=False
    )
    assert summary.results[0].failure == "wall_straight" and not video.reproduced and video.path.is_file()


def test_navigate_prints_the_failure_classes_and_films_k_failures(tmp_path, capsys):
    out = tmp_path / "out"
    args = [
        "navigate",
        "--demonstrator",
        "--trials",
        "2",
        "--out",
        str(out),
        "--camera-hw",
        "36",
        "64",
        "--world-param",
        "length_m=4",
        "--time-limit-factor",
        "0.1",
        "--no-progress",
    ]  # too little time to finish
    assert main([*args, "--video", "1"]) == 0
    printed = capsys.readouterr().out
    assert "failures: 2 timeout" in printed and f"wrote 1 video of 2 failed trials into {out / 'videos'}" in printed
    assert [p.name for p in (out / "videos").iterdir()] == [f"seed-{TRIAL_SEED_START}-timeout.mp4"]
    saved = json.loads((out / "trials.json").read_text())
    assert _frames(out / "videos" / f"seed-{TRIAL_SEED_START}-timeout.mp4")[1] == len(saved["results"][0]["path"]) - 1
    assert main([*args, "--video", "3", "--failure-filter", "walker"]) == 0
    assert "no walker failed trials to film" in capsys.readouterr().out


@pytest.mark.parametrize(
    "options, message",
    [
        (["--video", "-1"], "--video must be >= 0"),
        (["--video", "2", "--failure-filter", "crash"], "unknown failure class 'crash'"),
        (["--failure-filter", "obstacle"], "--failure-filter picks which failed trials --video films"),
    ],
)
def test_navigate_refuses_bad_video_options_in_one_line(options, message, tmp_path, capsys):
    assert main(["navigate", "--demonstrator", "--out", str(tmp_path), *options]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"fusionnav: error: {message}") and err.count("\n") == 1
    assert not (tmp_path / "trials.json").exists()
