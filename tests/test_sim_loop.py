"""The simulator drives through the robot's control loop: same results as the loop it replaced,
faults stop the simulated base as they stop the robot's, and no real time passes."""

import hashlib
import json
import math
import threading
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from fusionnav.robot.base import STOP
from fusionnav.robot.frames import Frame
from fusionnav.robot.watchdog import BAD_OUTPUT, STALE_FRAMES
from fusionnav.sim.camera import DEPTH_SCALE_M, CameraParams, SensorModel, SensorParams
from fusionnav.sim.dagger import aggregate
from fusionnav.sim.demonstrator import DemonstratorPolicy
from fusionnav.sim.parts import simulated_loop
from fusionnav.sim.record import record_dataset
from fusionnav.sim.robot import RUNNING, TIMEOUT, RobotParams, SimulatedRobot, time_limit_s
from fusionnav.sim.seeds import TRIAL_SEED_START
from fusionnav.sim.trials import drive_trial, run_trials, trial_settings
from fusionnav.sim.world_params import FAMILIES
from fusionnav.sim.worlds import generate_world

GOLDEN = json.loads((Path(__file__).parent / "data" / "loop_golden.json").read_text())
TINY_CAMERA = CameraParams(width=48, height=27)
SHORT = {"length_m": "5"}


def image_steering(color, depth, depth_scale_m=0.001):
    """A deterministic policy that looks at both images: towards the side with more free depth."""
    d = depth.astype(np.float64) * depth_scale_m
    c = color.astype(np.float64).mean(axis=2)
    half = d.shape[1] // 2
    return float(
        1.6 * np.tanh(d[:, :half].mean() - d[:, half:].mean())
        + 0.4 * np.tanh((c[:, :half].mean() - c[:, half:].mean()) / 40)
    )


def bold_steering(color, depth, depth_scale_m=0.001):  # beyond the robot's angular bound much of the time
    return 5 * image_steering(color, depth, depth_scale_m)


def digest(folder: Path) -> dict:
    return {p.name: hashlib.sha256(episode_bytes(p)).hexdigest() for p in sorted(folder.iterdir())}


def episode_bytes(path: Path) -> bytes:
    """A file's bytes; meta.json's without the fields that came after the golden file (its status and frame count)."""
    if path.name != "meta.json":
        return path.read_bytes()
    text = path.read_text()
    second_line = text.splitlines()[1]
    meta = json.loads(text)
    assert meta.pop("status") == "complete" and meta.pop("frames") > 0
    return (json.dumps(meta, indent=len(second_line) - len(second_line.lstrip())) + "\n").encode()


@pytest.mark.parametrize("family", FAMILIES)
def test_trials_through_the_control_loop_equal_those_of_the_loop_it_replaced(family):
    """tests/data/loop_golden.json holds the results of the same calls made before the simulator drove
    through ControlLoop (commit ba37026); every field, the path included, must be unchanged."""
    runs = [(image_steering, modality) for modality in ("fused", "color", "depth")]
    runs += [(bold_steering, "fused"), (DemonstratorPolicy(), "fused")]
    for policy, modality in runs:
        name = getattr(policy, "__name__", None) or policy.name
        expected = GOLDEN["trials"][f"{name}/{family}/{modality}"]
        summary = run_trials(
            policy, family, len(expected), modality=modality, world=SHORT, camera=TINY_CAMERA, progress=False
        )
        got = [asdict(r) for r in summary.results]
        assert [r["stopped_ticks"] for r in got] == [0] * len(expected)
        assert [{k: r[k] for k in expected[0]} for r in got] == expected, f"{name} {family} {modality}"
    assert any(r["clipped_commands"] > 0 for r in GOLDEN["trials"][f"bold_steering/{family}/fused"])


@pytest.mark.parametrize("family", FAMILIES)
def test_recorded_and_aggregated_episodes_are_byte_identical_to_the_loop_it_replaced(family, tmp_path):
    record_dataset(tmp_path / "rec", family, episodes=1, seed_start=10, world=SHORT, camera=TINY_CAMERA, progress=False)
    aggregate(
        image_steering,
        tmp_path / "dag",
        family,
        1,
        seed_start=500_010,
        beta=0.3,
        world=SHORT,
        camera=TINY_CAMERA,
        progress=False,
    )
    recorded = tmp_path / "rec" / "episodes" / f"{family}-s000010"
    aggregated = tmp_path / "dag" / "episodes" / f"dagger-{family}-s500010"
    assert "view_rays.f32" in digest(recorded)
    assert digest(recorded) == GOLDEN["record"][f"{family}/{family}-s000010"]
    assert digest(aggregated) == GOLDEN["dagger"][f"{family}/dagger-{family}-s500010"]


def old_loop_trial(policy, family, seed, params, camera, sensor, robot, modality):
    """The simulator's own loop as it was before it drove through ControlLoop, kept as the reference."""
    from fusionnav.sim.scene import SceneRenderer

    world = generate_world(family, seed, params, robot.radius_m)
    sim = SimulatedRobot(world, robot, time_limit_s(world, robot, 1.5))
    sensor_model = SensorModel(
        sensor, camera.width, camera.height, np.random.default_rng([seed, FAMILIES.index(family), 1])
    )
    blank_color = np.zeros((camera.height, camera.width, 3), dtype=np.uint8)
    blank_depth = np.zeros((camera.height, camera.width), dtype=np.uint16)
    commands = []
    with SceneRenderer(world, camera) as renderer:
        while sim.status == RUNNING:
            rgb, depth_m = renderer.render(sim.pose, sim.time_s)
            color = blank_color if modality == "depth" else sensor_model.color(rgb)
            depth = blank_depth if modality == "color" else sensor_model.depth(depth_m)
            command = float(policy(color, depth, depth_scale_m=DEPTH_SCALE_M))
            commands.append(command)
            sim.step(command)
    return (
        sim.status,
        round(sim.time_s, 3),
        np.round(sim.path_array(), 4).tolist(),
        sim.clipped_commands,
        round(float(np.mean(np.abs(commands))), 5),
    )


@pytest.mark.parametrize("modality", ["fused", "depth"])
def test_a_trained_net_drives_every_trial_as_the_old_loop_did(tiny_run, modality):
    from fusionnav.policy import load_policy, set_torch_threads

    set_torch_threads(1)
    policy = load_policy(tiny_run, modality=modality)
    params, camera, sensor, robot, _ = trial_settings(
        "known", 2, TRIAL_SEED_START, modality, SHORT, TINY_CAMERA, None, None, 1.5
    )
    for seed in (TRIAL_SEED_START, TRIAL_SEED_START + 1):
        _, result = drive_trial(policy, "known", seed, params, camera, sensor, robot, modality)
        assert (
            result.outcome,
            result.time_s,
            result.path,
            result.clipped_commands,
            result.mean_abs_angular_velocity_radps,
        ) == old_loop_trial(policy, "known", seed, params, camera, sensor, robot, modality)
        assert result.stopped_ticks == 0 and result.nonfinite_commands == 0


def test_a_non_finite_output_stops_the_simulated_base_and_the_trial_records_it():
    outputs = iter([0.3] * 10 + [math.nan] * 5)

    def fails_after_two_seconds(color, depth, depth_scale_m=0.001):
        return next(outputs, 0.0)

    summary = run_trials(
        fails_after_two_seconds,
        "known",
        1,
        world={**SHORT, "obstacle_density_per_m": "0"},
        camera=TINY_CAMERA,
        sensor=SensorParams.ideal(),
        progress=False,
    )
    result = summary.results[0]
    assert result.nonfinite_commands == 5 and result.stopped_ticks == 5 and result.faults == {BAD_OUTPUT: 5}
    path = np.array(result.path)
    assert np.ptp(path[10:16], axis=0).max() == 0  # stood still for the five stopped periods
    assert np.linalg.norm(path[16] - path[15]) > 0.015  # and drove on once the output was finite again


def test_a_policy_that_only_outputs_nan_never_moves_and_fails_as_nonfinite_command():
    summary = run_trials(
        lambda c, d, depth_scale_m=0.001: math.nan, "known", 1, world=SHORT, camera=TINY_CAMERA, progress=False
    )
    result = summary.results[0]
    assert result.outcome == TIMEOUT and result.failure == "nonfinite_command"
    assert result.nonfinite_commands == result.stopped_ticks == len(result.path) - 1
    assert result.path_length_m == 0 and result.mean_abs_angular_velocity_radps == 0


class FreezesAfter:
    """A camera that stops delivering new frames after `frames` of them (a stalled driver)."""

    def __init__(self, camera, frames: int):
        self.camera, self.frames, self.frozen = camera, frames, None

    def latest(self) -> Frame:
        if self.frozen is not None:
            return self.frozen
        frame = self.camera.latest()
        if frame.sequence >= self.frames:
            self.frozen = frame
        return frame

    def close(self):
        pass


def test_stale_frames_stop_the_simulated_base_as_on_the_robot():
    params, _, _, robot, _ = trial_settings("known", 1, TRIAL_SEED_START, "fused", SHORT, None, None, None, 1.5)
    world = generate_world("known", TRIAL_SEED_START, params, robot.radius_m)
    sim = SimulatedRobot(world, robot, time_limit_s(world, robot))
    loop = simulated_loop(sim, lambda color, depth, depth_scale_m: 0.0)
    loop.source = FreezesAfter(loop.source, 10)
    ticks = []
    loop.run(stop=loop.base.ended, on_tick=ticks.append)
    # the tenth frame (1.8 s) still drives two more periods; at 2.4 s it is 0.6 s old, past the 0.5 s timeout
    assert [t.fault for t in ticks[:12]] == [None] * 12
    assert {t.fault for t in ticks[12:]} == {STALE_FRAMES} and all(t.command == STOP for t in ticks[12:])
    assert sim.status == TIMEOUT and np.ptp(sim.path_array()[13:], axis=0).max() == 0
    assert loop.stats.stopped_ticks == len(ticks) - 12 and loop.watchdog.stops == 1


def test_the_simulation_runs_faster_than_real_time_and_never_sleeps(monkeypatch):
    def no_waiting(*args, **kwargs):
        raise AssertionError("the simulated loop waited in real time")

    monkeypatch.setattr(time, "sleep", no_waiting)
    monkeypatch.setattr(threading.Event, "wait", no_waiting)
    started = time.perf_counter()
    summary = run_trials(DemonstratorPolicy(), "known", 1, world=SHORT, camera=TINY_CAMERA, progress=False)
    assert summary.results[0].outcome == "goal"
    assert time.perf_counter() - started < summary.results[0].time_s / 4


def test_the_loop_takes_the_robots_rate_speed_bound_and_wheels():
    robot = RobotParams(linear_velocity_mps=0.2, control_hz=10, max_angular_velocity_radps=0.5)
    params, _, _, _, _ = trial_settings("known", 1, TRIAL_SEED_START, "fused", SHORT, None, None, robot, 1.5)
    world = generate_world("known", TRIAL_SEED_START, params, robot.radius_m)
    loop = simulated_loop(SimulatedRobot(world, robot, time_limit_s(world, robot)), lambda c, d, s: 2.0)
    assert loop.config.period_s == pytest.approx(0.1) and loop.config.linear_velocity_mps == 0.2
    command = loop.command_for(2.0)
    assert command.angular_velocity_radps == 0.5 and loop.drive == robot.drive
