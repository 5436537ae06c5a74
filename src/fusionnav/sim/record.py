"""Recording demonstrations in simulation: one episode per seeded world, in the core episode format.

Each episode is the demonstrator driving one world from its start to its goal line at the
robot's control rate (5 Hz) and fixed linear velocity (0.1 m/s), with noise injection on by
default. Every frame holds the camera's colour and depth at that moment and, as its label, the
demonstrator's angular velocity command in effect (what a teleoperated recording over ROS
would hold). The demonstrator drives through the robot's control loop (`fusionnav.sim.parts`), as
trials and DAgger do; it needs no images, so the run is driven first and rendered after: the
metadata can then say how many frames the episode has and how it ended.

Seeds: recording uses world seeds below `TRIAL_SEED_START` (1,000,000); closed-loop trials use
seeds from it upwards, so a policy is never tested in a world it was trained in.

Resuming: episodes are named `<family>-s<seed:06d>`. Rerunning into the same directory keeps
every finished episode, re-records any that an interruption cut short, and refuses to mix
episodes recorded with other settings.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import queue
import shutil
import time
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from fusionnav import __version__
from fusionnav.data.episodes import DatasetError, Episode, EpisodeMeta, EpisodeWriter, check_frame_size, init_dataset
from fusionnav.errors import UserError
from fusionnav.parallel import child_environment, run_with_parent
from fusionnav.sim.camera import DEPTH_SCALE_M, CameraParams, SensorModel, SensorParams
from fusionnav.sim.demonstrator import Demonstrator, DemonstratorParams
from fusionnav.sim.parts import simulated_loop
from fusionnav.sim.robot import RobotParams, SimulatedRobot, time_limit_s
from fusionnav.sim.seeds import check_recording_seeds
from fusionnav.sim.world_params import FAMILIES, WorldParams, check_family, world_params
from fusionnav.sim.worlds import generate_world


@dataclass(frozen=True)
class RecordSettings:
    """Everything that decides an episode besides its seed."""

    family: str = "known"
    world: WorldParams | None = None  # None: the family's defaults
    camera: CameraParams = field(default_factory=CameraParams)
    sensor: SensorParams = field(default_factory=SensorParams)
    robot: RobotParams = field(default_factory=RobotParams)
    demonstrator: DemonstratorParams = field(default_factory=DemonstratorParams.recording)

    @property
    def world_params(self) -> WorldParams:
        return self.world or world_params(self.family)

    def to_json(self) -> dict:
        return {
            "family": self.family,
            "world_params": self.world_params.to_json(),
            "camera": self.camera.to_json(),
            "sensor": self.sensor.to_json(),
            "robot": self.robot.to_json(),
            "demonstrator": self.demonstrator.to_json(),
        }


# the view rays stored with every recorded frame: across the camera's horizontal field of view (±34°),
# how far the robot disc could drive straight along each before it touches something, up to 6 m
VIEW_RAYS = {"count": 35, "half_angle_deg": 34.0, "range_m": 6.0}


def view_ray_eye(world, robot: RobotParams) -> Demonstrator:
    """A demonstrator used only for its `free_distances(pose)` along the VIEW_RAYS."""
    params = DemonstratorParams(
        view_half_angle_deg=VIEW_RAYS["half_angle_deg"], view_rays=VIEW_RAYS["count"], view_range_m=VIEW_RAYS["range_m"]
    )
    return Demonstrator(world, params, robot)


def episode_name(family: str, seed: int) -> str:
    return f"{family}-s{seed:06d}"


@dataclass
class Demonstration:
    """A demonstrator run before rendering: poses, times and labels of every frame, and how it ended."""

    world: object
    poses: list
    times_s: list[float]
    labels_radps: list[float]  # the demonstrator's command in effect at each frame
    executed_radps: list[float]  # what the robot was sent (differs while noise is injected)
    outcome: str

    @property
    def perturbed_fraction(self) -> float:
        pairs = list(zip(self.labels_radps, self.executed_radps))
        return sum(a != b for a, b in pairs) / len(pairs) if pairs else 0.0


def recorded_demonstrator(dataset_root: str | Path) -> DemonstratorParams | None:
    """The demonstrator that labelled a simulator data set, read from its first recorded demonstration's settings,
    with its noise injection off: what its labels mean at any pose (the route's obstacle shadow and
    berth, lookahead, rates). None where the data holds no simulator recording to read it from."""
    return _from_recorded_settings(
        dataset_root, lambda s: replace(DemonstratorParams.from_json(s["demonstrator"]), noise_probability=0.0)
    )


def recorded_camera(dataset_root: str | Path) -> CameraParams | None:
    """The camera a simulator data set's first demonstration was recorded with (its size and pose on the
    robot); None where the data holds no simulator recording to read it from."""
    return _from_recorded_settings(dataset_root, lambda s: CameraParams(**s["camera"]))


def _from_recorded_settings(dataset_root: str | Path, read):
    """`read(settings)` of a data set's first recorded demonstration (not a DAgger episode, whose labeller
    may have been set apart); None where there is none, or its settings do not read."""
    episodes = Path(dataset_root) / "episodes"
    recorded = sorted(p for p in episodes.iterdir() if (p / "meta.json").is_file()) if episodes.is_dir() else []
    for path in recorded:
        try:
            meta = json.loads((path / "meta.json").read_text())
            if meta.get("source") != "sim":
                continue
            return read(meta["extra"]["settings"])
        except (OSError, ValueError, KeyError, TypeError, AttributeError, UserError):  # (UserError: values refused)
            return None
    return None


def drive_demonstrator(world, settings: RecordSettings, seed: int) -> Demonstration:
    """Drive the demonstrator (with its noise injection) through `world` until the run ends, through
    the robot's control loop with a camera that takes no images (`fusionnav.sim.parts`)."""
    robot = SimulatedRobot(world, settings.robot, time_limit_s(world, settings.robot))
    rng = np.random.default_rng([seed, FAMILIES.index(settings.family), 2])  # streams: 0 world, 1 sensor, 2 noise
    demonstrator = Demonstrator(world, settings.demonstrator, settings.robot, rng)
    loop = simulated_loop(robot, None)
    poses, times, labels, sent = [], [], [], []

    def teleoperator(color, depth, depth_scale_m) -> float:  # what the demonstrator does at the frame's pose
        label, executed = demonstrator.step(loop.source.pose, loop.source.time_s)
        poses.append(loop.source.pose)
        times.append(loop.source.time_s)
        labels.append(label)
        sent.append(executed)
        return executed

    loop.policy = teleoperator
    loop.run(stop=loop.base.ended)
    return Demonstration(world, poses, times, labels, sent, robot.status)


def _is_complete(path: Path, settings_json: dict) -> bool:
    """Whether an existing episode is finished; raises if it was recorded with other settings."""
    try:
        meta = json.loads((path / "meta.json").read_text())
    except (OSError, json.JSONDecodeError):
        return False
    extra = meta.get("extra", {})
    if extra.get("settings") != settings_json:
        raise UserError(f"{path} was recorded with other settings than this run's; record into a new --out directory")
    try:
        return len(Episode(path)) == extra.get("frames")
    except DatasetError:
        return False


def record_episode(dataset_root: str | Path, seed: int, settings: RecordSettings) -> dict:
    """Record (or keep, when already complete) the episode of one seed; returns a one-line summary."""
    from fusionnav.sim.scene import SceneRenderer

    started = time.perf_counter()
    name = episode_name(settings.family, seed)
    path = Path(dataset_root) / "episodes" / name
    settings_json = settings.to_json()
    if path.exists():
        if _is_complete(path, settings_json):
            return {"name": name, "seed": seed, "frames": len(Episode(path)), "outcome": "kept", "seconds": 0.0}
        shutil.rmtree(path)  # cut short by an interruption: the same seed records it again identically
    world = generate_world(settings.family, seed, settings.world_params, settings.robot.radius_m)
    run = drive_demonstrator(world, settings, seed)
    cam = settings.camera
    meta = EpisodeMeta(
        source="sim",
        environment=name,
        family=settings.family,
        color_shape=(cam.height, cam.width, 3),
        depth_shape=(cam.height, cam.width),
        depth_scale_m=DEPTH_SCALE_M,
        intrinsics=cam.intrinsics(),
        extra={
            "world_seed": seed,
            "family": settings.family,
            "world_params": settings_json["world_params"],
            "world": world.summary(),
            "frames": len(run.poses),
            "outcome": run.outcome,
            "perturbed_fraction": round(run.perturbed_fraction, 4),
            "control_hz": settings.robot.control_hz,
            "settings": settings_json,
            "fusionnav_version": __version__,
        },
        view_rays=dict(VIEW_RAYS),
    )
    sensor = SensorModel(
        settings.sensor, cam.width, cam.height, np.random.default_rng([seed, FAMILIES.index(settings.family), 1])
    )
    v = settings.robot.linear_velocity_mps
    eye = view_ray_eye(world, settings.robot)
    with SceneRenderer(world, cam) as renderer, EpisodeWriter(dataset_root, name, meta) as writer:
        for pose, t, label in zip(run.poses, run.times_s, run.labels_radps):
            rgb, depth_m = renderer.render(pose, t)
            writer.append(sensor.color(rgb), sensor.depth(depth_m), label, v, t, eye.free_distances(pose)[1])
    return {
        "name": name,
        "seed": seed,
        "frames": len(run.poses),
        "outcome": run.outcome,
        "seconds": time.perf_counter() - started,
    }


def _claim(next_index, count: int) -> int | None:
    """The index of the next seed nobody has taken yet, or None when all are taken."""
    with next_index.get_lock():
        index = next_index.value
        if index >= count:
            return None
        next_index.value = index + 1
        return index


def _worker(root, seeds: list[int], settings: RecordSettings, next_index, results) -> None:
    """A recording process: takes seeds until none are left; reports each episode (or its error) on `results`."""
    try:
        while (index := _claim(next_index, len(seeds))) is not None:
            results.put(("episode", record_episode(root, seeds[index], settings)))
    except BaseException as err:  # the parent re-raises it
        results.put(("error", err))
    finally:
        results.put(("done", None))


def _record_in_parallel(root: Path, seeds: list[int], settings: RecordSettings, workers: int, on_episode) -> None:
    """Record `seeds` in `workers` processes: this one and `workers - 1` children, all taking seeds from one
    shared counter. This process starts recording at once, so the children's start-up (Python, MuJoCo,
    an OpenGL context) overlaps with work instead of delaying it."""
    context = multiprocessing.get_context("spawn")
    next_index, results = context.Value("i", 0), context.Queue()
    with child_environment(LP_NUM_THREADS="1"):  # the workers share the cores; one Mesa thread each
        children = [
            context.Process(
                target=run_with_parent,
                args=(os.getpid(), _worker, root, seeds, settings, next_index, results),
                daemon=True,
            )
            for _ in range(workers - 1)
        ]
        for child in children:
            child.start()
    running = len(children)

    def collect(block: bool) -> None:
        nonlocal running
        while running:
            try:
                kind, value = results.get(timeout=1.0) if block else results.get_nowait()
            except queue.Empty:
                if not block:
                    return
                if not any(child.is_alive() for child in children):
                    codes = [child.exitcode for child in children]
                    raise RuntimeError(f"a recording process died without reporting (exit codes {codes})") from None
                continue
            if kind == "episode":
                on_episode(value)
            elif kind == "error":
                raise value
            else:
                running -= 1

    try:
        while (index := _claim(next_index, len(seeds))) is not None:
            on_episode(record_episode(root, seeds[index], settings))
            collect(block=False)
        collect(block=True)
        for child in children:
            child.join()
    finally:
        for child in children:
            if child.is_alive():
                child.terminate()
                child.join()


@dataclass
class RecordSummary:
    out_dir: Path
    family: str
    episodes: list[dict]  # one summary per seed, in seed order
    seconds: float

    @property
    def frames(self) -> int:
        return sum(e["frames"] for e in self.episodes)

    @property
    def outcomes(self) -> dict:
        return dict(Counter(e["outcome"] for e in self.episodes))


def record_dataset(
    out_dir: str | Path,
    family: str = "known",
    episodes: int = 10,
    seed_start: int = 0,
    workers: int = 1,
    world: WorldParams | dict | None = None,
    camera: CameraParams | None = None,
    sensor: SensorParams | None = None,
    robot: RobotParams | None = None,
    demonstrator: DemonstratorParams | None = None,
    progress: bool = True,
) -> RecordSummary:
    """Record `episodes` demonstrations in worlds `seed_start`, `seed_start + 1`, ... of `family`.

    `world` is a WorldParams or a dict of overrides of the family's defaults. With `workers` > 1
    episodes are recorded in that many processes, this one included (each child renders with one
    Mesa thread).
    """
    check_family(family)
    check_recording_seeds(seed_start, episodes)
    if workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    params = world if isinstance(world, WorldParams) else world_params(family, world)
    settings = RecordSettings(
        family,
        params,
        camera or CameraParams(),
        sensor or SensorParams(),
        robot or RobotParams(),
        demonstrator or DemonstratorParams.recording(),
    )
    params.validate(settings.robot.radius_m)
    root = init_dataset(out_dir)
    check_frame_size(root, (settings.camera.height, settings.camera.width, 3))
    seeds = list(range(seed_start, seed_start + episodes))
    started = time.perf_counter()
    done: list[dict] = []
    bar = tqdm(total=episodes, unit="episode", desc=f"sim record {family}", disable=not progress)
    try:
        if workers == 1:
            for seed in seeds:
                done.append(record_episode(root, seed, settings))
                _advance(bar, done)
        else:

            def on_episode(result: dict) -> None:
                done.append(result)
                _advance(bar, done)

            _record_in_parallel(root, seeds, settings, min(workers, episodes), on_episode)
    finally:
        bar.close()
    done.sort(key=lambda e: e["seed"])
    return RecordSummary(root, family, done, time.perf_counter() - started)


def _advance(bar, done: list[dict]) -> None:
    bar.update(1)
    bar.set_postfix(frames=sum(e["frames"] for e in done), refresh=False)
