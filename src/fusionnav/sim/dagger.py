"""DAgger-style data aggregation (Ross et al. 2011) in simulation: the trained policy drives, the
demonstrator labels.

A net trained only on the demonstrator's own runs has never seen the states its own mistakes lead
to, so small errors compound. Here the policy drives seeded worlds (with probability `beta` a step
executes the demonstrator's command instead, the usual mixture that keeps early rounds near the
route), and every frame is stored with the command the demonstrator would give *in that state*
(its noise-free, undelayed decision). The episodes go into a dataset in the core format, next to the
demonstrations; retraining on the union is one DAgger round:

    fusionnav sim dagger runs/netemb --family known --episodes 20 --out data
    fusionnav train --model netemb --data data --out runs/netemb-dagger1

An episode ends at the goal line, at a collision (the frames up to it are the most useful ones)
or at the time limit. Episodes are named `dagger-<family>-s<seed>`; seeds default to a range
(500,000 up) that `sim record` does not reach by default and trials (1,000,000 up) never use.
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from fusionnav import __version__
from fusionnav.atomic import write_json_atomic
from fusionnav.data.episodes import EpisodeMeta, EpisodeWriter, check_frame_size, init_dataset
from fusionnav.errors import UserError
from fusionnav.sim.camera import DEPTH_SCALE_M, CameraParams, SensorModel, SensorParams
from fusionnav.sim.demonstrator import Demonstrator, DemonstratorParams
from fusionnav.sim.parts import simulated_loop
from fusionnav.sim.record import VIEW_RAYS, _is_complete, view_ray_eye
from fusionnav.sim.robot import RobotParams, SimulatedRobot, time_limit_s
from fusionnav.sim.seeds import DAGGER_SEED_START, check_recording_seeds
from fusionnav.sim.world_params import FAMILIES, WorldParams, check_family, world_params
from fusionnav.sim.worlds import generate_world


@dataclass
class DaggerEpisode:
    name: str
    seed: int
    frames: int
    outcome: str  # goal, collision, timeout, or kept (already recorded)
    policy_steps: int  # steps that executed the policy's command (the rest: the demonstrator's)
    mean_disagreement_radps: float  # mean |policy - demonstrator| over the episode


def aggregate(
    policy,
    out_dir: str | Path,
    family: str = "known",
    episodes: int = 10,
    seed_start: int = DAGGER_SEED_START,
    beta: float = 0.3,
    world: WorldParams | dict | None = None,
    camera: CameraParams | None = None,
    sensor: SensorParams | None = None,
    robot: RobotParams | None = None,
    time_limit_factor: float = 1.5,
    policy_name: str = "",
    progress: bool = True,
    expert: DemonstratorParams | None = None,
) -> list[DaggerEpisode]:
    """Drive `policy` in worlds `seed_start`.. of `family` and write the demonstrator-labelled episodes into `out_dir`.

    `expert` labels them (give the demonstrator that labelled the data set's demonstrations,
    `fusionnav.sim.record.recorded_demonstrator`; default: the default one). Its noise injection is
    switched off: a label is the expert's decision in the state reached."""
    from fusionnav.sim.scene import SceneRenderer

    check_family(family)
    check_recording_seeds(seed_start, episodes)
    if not 0 <= beta <= 1:
        raise UserError(f"--beta must be within 0-1, got {beta}")
    params = world if isinstance(world, WorldParams) else world_params(family, world)
    camera, sensor, robot = camera or CameraParams(), sensor or SensorParams(), robot or RobotParams()
    params.validate(robot.radius_m)
    expert_params = replace(expert or DemonstratorParams(), noise_probability=0.0)
    settings = {
        "family": family,
        "world_params": params.to_json(),
        "camera": camera.to_json(),
        "sensor": sensor.to_json(),
        "robot": robot.to_json(),
        "demonstrator": expert_params.to_json(),
        "beta": beta,
        "policy": policy_name,
        "time_limit_factor": time_limit_factor,
    }
    root = init_dataset(out_dir)
    check_frame_size(root, (camera.height, camera.width, 3))
    done: list[DaggerEpisode] = []
    bar = tqdm(
        range(seed_start, seed_start + episodes), unit="episode", desc=f"sim dagger {family}", disable=not progress
    )
    for seed in bar:
        name = f"dagger-{family}-s{seed:06d}"
        path = root / "episodes" / name
        if path.exists():
            try:
                complete = _is_complete(path, settings)
            except UserError:
                raise UserError(
                    f"{path} was aggregated with other settings (another policy, beta or world); "
                    "a new DAgger round needs new worlds: pass another --seed-start"
                ) from None
            if complete:
                done.append(DaggerEpisode(name, seed, 0, "kept", 0, 0.0))
                continue
            shutil.rmtree(path)  # cut short: the same seed records it again identically
        w = generate_world(family, seed, params, robot.radius_m)
        sim = SimulatedRobot(w, robot, time_limit_s(w, robot, time_limit_factor))
        labeller = Demonstrator(w, expert_params, robot)
        sensor_model = SensorModel(
            sensor, camera.width, camera.height, np.random.default_rng([seed, FAMILIES.index(family), 1])
        )
        mix = np.random.default_rng([seed, FAMILIES.index(family), 3])
        meta = EpisodeMeta(
            source="sim-dagger",
            environment=name,
            family=family,
            color_shape=(camera.height, camera.width, 3),
            depth_shape=(camera.height, camera.width),
            depth_scale_m=DEPTH_SCALE_M,
            intrinsics=camera.intrinsics(),
            extra={
                "world_seed": seed,
                "family": family,
                "world": w.summary(),
                "control_hz": robot.control_hz,
                "settings": settings,
                "fusionnav_version": __version__,
            },
            view_rays=dict(VIEW_RAYS),
        )
        eye = view_ray_eye(w, robot)
        with SceneRenderer(w, camera) as renderer, EpisodeWriter(root, name, meta) as writer:

            def images(pose, time_s):
                rgb, depth_m = renderer.render(pose, time_s)
                return sensor_model.color(rgb), sensor_model.depth(depth_m)

            loop = simulated_loop(sim, policy, images)
            loop.policy = mixture = _LabelledMixture(policy, labeller, loop.source, mix, beta)

            def store(tick) -> None:  # every frame the loop took, with the expert's label in that state
                frame = loop.source.latest()
                writer.append(
                    frame.color,
                    frame.depth,
                    mixture.label,
                    robot.linear_velocity_mps,
                    frame.timestamp_s,
                    eye.free_distances(loop.source.pose)[1],
                )

            loop.run(stop=loop.base.ended, on_tick=store)
            frames, policy_steps, disagreement = writer.num_frames, mixture.policy_steps, mixture.disagreement
        _finish(path, frames, sim.status)
        done.append(
            DaggerEpisode(
                name, seed, frames, sim.status, policy_steps, float(np.mean(disagreement)) if disagreement else 0.0
            )
        )
        bar.set_postfix(collisions=sum(e.outcome == "collision" for e in done), refresh=False)
    bar.close()
    return done


class _LabelledMixture:
    """The loop's policy during aggregation: labels the frame's state with the expert's decision and
    returns, with probability `beta`, that decision, else the policy's output (a non-finite one
    stops the base through the watchdog, and counts as 0 in the disagreement)."""

    def __init__(self, policy, expert: Demonstrator, camera, mix: np.random.Generator, beta: float):
        self.policy, self.expert, self.camera, self.mix, self.beta = policy, expert, camera, mix, beta
        self.label = math.nan
        self.policy_steps = 0
        self.disagreement: list[float] = []

    def __call__(self, color, depth, depth_scale_m) -> float:
        self.expert.observe(self.camera.pose, self.camera.time_s)
        self.label = self.expert.decide(self.camera.pose)
        command = float(self.policy(color, depth, depth_scale_m))
        self.disagreement.append(abs((command if math.isfinite(command) else 0.0) - self.label))
        if self.mix.random() < self.beta:
            return self.label
        self.policy_steps += 1
        return command


def _finish(path: Path, frames: int, outcome: str) -> None:
    """Record in meta.json how many frames the episode has (what `_is_complete` checks) and how it ended."""
    meta_path = path / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["extra"].update({"frames": frames, "outcome": outcome})
    write_json_atomic(meta_path, meta, indent=1)


def summarize(episodes: list[DaggerEpisode]) -> str:
    new = [e for e in episodes if e.outcome != "kept"]
    if not new:
        return f"nothing new: all {len(episodes)} episodes were there from before"
    outcomes = {o: sum(e.outcome == o for e in new) for o in ("goal", "collision", "timeout")}
    frames = sum(e.frames for e in new)
    steps = sum(e.policy_steps for e in new)
    disagreement = (
        np.average([e.mean_disagreement_radps for e in new], weights=[e.frames for e in new]) if frames else 0.0
    )
    kept = len(episodes) - len(new)
    return (
        f"{len(new)} new episodes, {frames} frames ({steps} steps driven by the policy); the policy reached the goal "
        f"in {outcomes['goal']}, collided in {outcomes['collision']}, timed out in {outcomes['timeout']}; mean "
        f"|policy - demonstrator| {disagreement:.3f} rad/s" + (f"; {kept} episodes kept from before" if kept else "")
    )
