"""Closed-loop trials: a policy drives the simulated robot from images, as it would the real one.

Each trial is one world (`family`, seed); the robot starts at the world's start pose and drives
through the robot's own control loop (`fusionnav.robot.loop.ControlLoop`, wired to the
simulator's camera, base and clock in `fusionnav.sim.parts`): at every control step (5 Hz) the
camera's colour and depth go to the policy, whose angular velocity (clipped to the robot's
bound) drives the wheels through the paper's kinematics at the fixed linear velocity. The
robot's watchdog guards it as on the robot: a non-finite output stops the base for that period,
and the trial records every such stop (`stopped_ticks`, `faults`). A trial succeeds when the robot crosses the goal line without touching anything before its time limit
(1.5 times the demonstrator route's duration, plus 10 s).

A policy is any callable `policy(color, depth, depth_scale_m=0.001) -> angular velocity (rad/s)`
on raw frames: colour (H, W, 3) uint8 RGB, depth (H, W) uint16 (0 = no reading). `modality`
"color" or "depth" zeroes the other input before the policy sees it, the paper's way of
simulating a failed sensor. A policy with a `backend` (`TorchPolicy`, `OnnxPolicy`) has it recorded in
trials.json: what ran the net, on which file and graph. An oracle may also define `sim_reset(world, robot)` and
`sim_observe(pose, time_s)` to receive the true state (see `DemonstratorPolicy`).

Every failed trial carries a failure class (`fusionnav.sim.failures`: which wall, obstacle or
walker it hit, or why it ran out of time), decided from the world's geometry where it ended.

Trial seeds start at `TRIAL_SEED_START` (1,000,000); recording seeds stay below it, so no
trial world was ever recorded for training (`fusionnav.sim.seeds` holds every range).
"""

from __future__ import annotations

import contextlib
import csv
import math
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy.stats import binomtest
from tqdm import tqdm

from fusionnav.atomic import atomic_path, write_json_atomic
from fusionnav.errors import UserError
from fusionnav.modalities import MODALITIES, check_modality  # noqa: F401  (MODALITIES re-exported by fusionnav.sim)
from fusionnav.sim.camera import CameraParams, SensorModel, SensorParams
from fusionnav.sim.failures import (
    FAILURE_CLASSES,
    classify_failure,
    closest_approach_m,
    contact_bearing_deg,
    corridor_progress,
    failure_details,
    is_side_on,
    touched_obstacle_kind,
)
from fusionnav.sim.parts import no_images, simulated_loop
from fusionnav.sim.robot import COLLISION, GOAL, TIMEOUT, RobotParams, SimulatedRobot, time_limit_s
from fusionnav.sim.seeds import TRIAL_SEED_START, check_trial_seeds
from fusionnav.sim.world import World
from fusionnav.sim.world_params import FAMILIES, WorldParams, check_family, world_params
from fusionnav.sim.worlds import generate_world

CSV_FIELDS = [
    "seed",
    "outcome",
    "success",
    "collision",
    "time_s",
    "time_limit_s",
    "path_length_m",
    "route_length_m",
    "mean_abs_angular_velocity_radps",
    "nonfinite_commands",
    "clipped_commands",
    "failure",
    "progress",
    "stopped_ticks",
]


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a success rate (scipy's); (0, 1) when there were no trials."""
    if trials <= 0:
        return 0.0, 1.0
    interval = binomtest(successes, trials).proportion_ci(confidence_level=confidence, method="wilson")
    return float(interval.low), float(interval.high)


def mcnemar_exact_p(only_a: int, only_b: int) -> float:
    """McNemar's exact two-sided p from the discordant pairs: worlds only `a` succeeded in, only `b`."""
    if only_a + only_b == 0:
        return 1.0
    return float(binomtest(min(only_a, only_b), only_a + only_b, 0.5).pvalue)


@dataclass
class TrialResult:
    seed: int
    outcome: str  # goal | collision | timeout
    time_s: float
    time_limit_s: float
    path_length_m: float
    route_length_m: float  # the demonstrator route's length in this world, for scale
    mean_abs_angular_velocity_radps: float
    nonfinite_commands: int  # NaN/inf outputs: the watchdog stopped the base for that period
    clipped_commands: int  # outputs beyond the robot's angular velocity limit
    world: dict
    path: list = field(repr=False)  # [[x, y], ...] metres, one point per control step
    failure: str | None = None  # one of FAILURE_CLASSES for a failed trial (fusionnav.sim.failures), None for a success
    progress: float = 0.0  # the furthest it got, as a fraction of the corridor from the start to the goal line
    stopped_ticks: int = 0  # control periods the watchdog held the base still (robot/watchdog.py)
    faults: dict = field(default_factory=dict)  # those periods by the watchdog's reason: {"bad_output": 3, ...}
    contact_bearing_deg: float | None = None  # a collision: where it touched, from the heading (fusionnav.sim.failures)
    side_on: bool = False  # a collision that touched outside the camera's horizontal field of view
    obstacle_kind: str | None = None  # an obstacle collision: the kind it touched (cone, stool, ...)
    # the closest the robot's edge came to walls, walkers and each obstacle kind it passed (m; fusionnav.sim.failures)
    closest_m: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.outcome == GOAL

    @property
    def collision(self) -> bool:
        return self.outcome == COLLISION

    def row(self) -> dict:
        raw = {k: v for k, v in asdict(self).items() if k in CSV_FIELDS}
        return {**raw, "success": int(self.success), "collision": int(self.collision)}


@dataclass
class TrialSummary:
    family: str
    modality: str
    policy: str
    seed_start: int
    results: list[TrialResult]
    settings: dict
    seconds: float
    files: dict = field(default_factory=dict)  # what was written: json, csv, paths
    backend: dict | None = None  # what ran the policy (its `backend`: torch, or ONNX Runtime on which file and graph)

    @property
    def trials(self) -> int:
        return len(self.results)

    @property
    def successes(self) -> int:
        return sum(r.success for r in self.results)

    @property
    def success_rate(self) -> float:
        return self.successes / self.trials if self.trials else 0.0

    @property
    def ci95(self) -> tuple[float, float]:
        return wilson_interval(self.successes, self.trials)

    def count(self, outcome: str) -> int:
        return sum(r.outcome == outcome for r in self.results)

    @property
    def failures(self) -> dict[str, int]:
        """How many trials failed for each reason, every class of FAILURE_CLASSES in order."""
        return {kind: sum(r.failure == kind for r in self.results) for kind in FAILURE_CLASSES}

    @property
    def side_on(self) -> dict[str, int]:
        """Of each class's collisions, how many touched outside the camera's field of view."""
        return {kind: sum(r.failure == kind and r.side_on for r in self.results) for kind in FAILURE_CLASSES}

    @property
    def obstacle_kinds(self) -> dict[str, int]:
        """The obstacle collisions by the kind touched, most frequent first."""
        kinds = Counter(r.obstacle_kind for r in self.results if r.failure == "obstacle" and r.obstacle_kind)
        return dict(kinds.most_common())

    @property
    def closest_approach_m(self) -> dict[str, dict]:
        """Per kind of thing (wall, walker, each obstacle kind), over the trials that passed one:
        the median and 10th percentile of how close the robot's edge came (m), and how many trials;
        tightest median first."""
        gaps: dict[str, list[float]] = {}
        for r in self.results:
            for kind, gap in r.closest_m.items():
                gaps.setdefault(kind, []).append(gap)
        table = {
            kind: {
                "median": round(float(np.median(v)), 3),
                "p10": round(float(np.percentile(v, 10)), 3),
                "trials": len(v),
            }
            for kind, v in gaps.items()
        }
        return dict(sorted(table.items(), key=lambda item: (item[1]["median"], item[0])))

    def closest_line(self) -> str:
        """E.g. "closest approach, median of trials: stool 0.00 m, cone 0.07 m, wall 0.12 m"."""
        parts = [f"{kind} {row['median']:.2f} m" for kind, row in self.closest_approach_m.items()]
        return "closest approach, median of trials: " + (", ".join(parts) or "nothing to pass")

    def failures_line(self) -> str:
        """E.g. "failures: 3 obstacle (2 side-on; cone 2, stool 1), 1 wall_corner, 1 timeout", most frequent first."""
        side_on, kinds = self.side_on, self.obstacle_kinds
        counted = sorted(((n, kind) for kind, n in self.failures.items() if n), key=lambda item: -item[0])
        return "failures: " + (
            ", ".join(
                f"{n} {kind}" + failure_details(side_on[kind], kinds if kind == "obstacle" else None)
                for n, kind in counted
            )
            or "none"
        )

    def line(self) -> str:
        low, high = self.ci95
        return (
            f"{self.policy} [{self.modality}] in {self.family} worlds: {self.successes}/{self.trials} succeeded "
            f"({100 * self.success_rate:.0f}%, 95% CI {100 * low:.0f}–{100 * high:.0f}%), "
            f"{self.count(COLLISION)} collisions, {self.count(TIMEOUT)} timeouts"
        )

    def to_json(self, with_paths: bool = True) -> dict:
        low, high = self.ci95
        results = []
        for r in self.results:
            entry = {**asdict(r), "success": r.success, "collision": r.collision}
            if not with_paths:
                entry.pop("path")
            results.append(entry)
        return {
            "family": self.family,
            "modality": self.modality,
            "policy": self.policy,
            "backend": self.backend,
            "trials": self.trials,
            "successes": self.successes,
            "success_rate": self.success_rate,
            "ci95": [low, high],
            "collisions": self.count(COLLISION),
            "timeouts": self.count(TIMEOUT),
            "failures": self.failures,
            "side_on": self.side_on,
            "obstacle_kinds": self.obstacle_kinds,
            "closest_approach_m": self.closest_approach_m,
            "seed_start": self.seed_start,
            "seconds": round(self.seconds, 2),
            "settings": self.settings,
            "results": results,
        }


def run_trials(
    policy,
    family: str,
    trials: int,
    seed_start: int = TRIAL_SEED_START,
    modality: str = "fused",
    out_dir: str | Path | None = None,
    world: WorldParams | dict | None = None,
    camera: CameraParams | None = None,
    sensor: SensorParams | None = None,
    robot: RobotParams | None = None,
    time_limit_factor: float = 1.5,
    policy_name: str | None = None,
    plot_trials: int = 12,
    progress: bool = True,
) -> TrialSummary:
    """Drive `policy` in worlds `seed_start`, `seed_start + 1`, ... of `family`; see the module docstring.

    With `out_dir`, writes `trials.json` (summary, success rate with Wilson 95% CI, every trial
    with its path), `trials.csv` (one row per trial) and `paths.png` (the first `plot_trials`
    trials drawn over their maps).
    """
    params, camera, sensor, robot, settings = trial_settings(
        family, trials, seed_start, modality, world, camera, sensor, robot, time_limit_factor
    )
    name = policy_name or getattr(policy, "name", None) or type(policy).__name__
    started = time.perf_counter()
    results, plotted = [], []
    bar = tqdm(
        range(seed_start, seed_start + trials), unit="trial", desc=f"navigate {family} {modality}", disable=not progress
    )
    for seed in bar:
        w, result = drive_trial(policy, family, seed, params, camera, sensor, robot, modality, time_limit_factor)
        results.append(result)
        if len(plotted) < plot_trials:
            plotted.append(_plotted(w, result))
        bar.set_postfix(success=f"{sum(r.success for r in results)}/{len(results)}", refresh=False)
    bar.close()
    seconds = time.perf_counter() - started
    summary = TrialSummary(
        family, modality, name, seed_start, results, settings, seconds, backend=getattr(policy, "backend", None)
    )
    if out_dir is not None:
        write_trials(summary, out_dir, plotted)
    return summary


def drive_trial(
    policy,
    family: str,
    seed: int,
    params: WorldParams,
    camera: CameraParams,
    sensor: SensorParams,
    robot: RobotParams,
    modality: str = "fused",
    time_limit_factor: float = 1.5,
    on_step=None,
) -> tuple[World, TrialResult]:
    """One trial: `policy` drives world `seed` of `family` (settings checked by `trial_settings`)
    through the robot's control loop, with the simulator's camera, base and clock
    (`fusionnav.sim.parts`).

    `on_step(pose, time_s, color, depth, command)`, when given, sees every control period: the pose
    and time the frames were taken at, the colour and depth exactly as the policy got them (after
    modality masking) and the policy's raw output (NaN when the policy was not asked).

    A policy whose `needs_images` is False (the demonstrator, which steers by the world's geometry)
    drives without rendering, unless `on_step` wants the frames: the same trial, in a fraction of the time."""
    from fusionnav.sim.scene import SceneRenderer

    w = generate_world(family, seed, params, robot.radius_m)
    sim = SimulatedRobot(w, robot, time_limit_s(w, robot, time_limit_factor))
    sensor_model = SensorModel(
        sensor, camera.width, camera.height, np.random.default_rng([seed, FAMILIES.index(family), 1])
    )
    reset = getattr(policy, "sim_reset", None)
    if reset:
        reset(w, robot)
    blank_color = np.zeros((camera.height, camera.width, 3), dtype=np.uint8)
    blank_depth = np.zeros((camera.height, camera.width), dtype=np.uint16)
    commands, nonfinite, clipped, faults = [], 0, 0, Counter()
    rendered = on_step is not None or getattr(policy, "needs_images", True)
    with SceneRenderer(w, camera) if rendered else contextlib.nullcontext() as renderer:

        def images(pose, time_s):
            rgb, depth_m = renderer.render(pose, time_s)
            color = blank_color if modality == "depth" else sensor_model.color(rgb)
            depth = blank_depth if modality == "color" else sensor_model.depth(depth_m)
            return color, depth

        loop = simulated_loop(sim, policy, images if rendered else no_images)
        observe = getattr(policy, "sim_observe", None)
        if observe:

            def observing_policy(color, depth, depth_scale_m):  # the oracle's view: the frame's true pose and time
                observe(loop.source.pose, loop.source.time_s)
                return policy(color, depth, depth_scale_m)

            loop.policy = observing_policy

        def count(tick) -> None:
            nonlocal nonfinite, clipped
            output = tick.policy_output_radps
            if tick.fault is not None:
                faults[tick.fault] += 1
            if output is not None and not math.isfinite(output):
                nonfinite += 1
            elif output is not None and abs(output) > robot.max_angular_velocity_radps:
                clipped += 1
            commands.append(output if tick.fault is None else 0.0)
            if on_step:
                frame = loop.source.latest()
                on_step(
                    loop.source.pose,
                    loop.source.time_s,
                    frame.color,
                    frame.depth,
                    math.nan if output is None else output,
                )

        loop.run(stop=loop.base.ended, on_tick=count)
    path = sim.path_array()
    failure = classify_failure(w, sim.status, path, sim.time_s, nonfinite, robot)
    bearing = contact_bearing_deg(w, sim.pose.x_m, sim.pose.y_m, sim.pose.theta_rad, sim.time_s, failure)
    obstacle_kind = touched_obstacle_kind(w, sim.pose.x_m, sim.pose.y_m, failure)
    times_s = np.minimum(
        np.arange(len(path)) / robot.control_hz, sim.time_s
    )  # a point per step; the last where it ended
    return w, TrialResult(
        seed=seed,
        outcome=sim.status,
        time_s=round(sim.time_s, 3),
        time_limit_s=round(sim.time_limit_s, 3),
        path_length_m=round(sim.distance_m, 4),
        route_length_m=round(w.plan(robot.radius_m).route_length_m, 4),
        mean_abs_angular_velocity_radps=round(float(np.mean(np.abs(commands))) if commands else 0.0, 5),
        nonfinite_commands=nonfinite,
        clipped_commands=clipped,
        world=w.summary(),
        path=np.round(path, 4).tolist(),
        failure=failure,
        progress=round(corridor_progress(w, path), 3),
        stopped_ticks=sum(faults.values()),
        faults=dict(faults),
        contact_bearing_deg=bearing,
        side_on=is_side_on(bearing, camera.horizontal_fov_deg / 2),
        obstacle_kind=obstacle_kind,
        closest_m=closest_approach_m(w, path, times_s, robot.radius_m),
    )


def trial_settings(family, trials, seed_start, modality, world, camera, sensor, robot, time_limit_factor):
    """Checked (world params, camera, sensor, robot, settings for trials.json); UserError on bad input."""
    check_family(family)
    check_trial_seeds(seed_start, trials)
    check_modality(modality)
    if not time_limit_factor > 0:
        raise UserError(f"time_limit_factor must be > 0, got {time_limit_factor}")
    params = world if isinstance(world, WorldParams) else world_params(family, world)
    camera, sensor, robot = camera or CameraParams(), sensor or SensorParams(), robot or RobotParams()
    params.validate(robot.radius_m)
    settings = {
        "world_params": params.to_json(),
        "camera": camera.to_json(),
        "sensor": sensor.to_json(),
        "robot": robot.to_json(),
        "time_limit_factor": time_limit_factor,
    }
    return params, camera, sensor, robot, settings


def _plotted(w, result: TrialResult) -> tuple:
    ending = result.outcome if result.failure in (None, result.outcome) else f"{result.outcome} ({result.failure})"
    return w, np.asarray(result.path), result.outcome, f"seed {result.seed}: {ending} after {result.time_s:.0f} s"


_WORKER_POLICY = None  # the policy of a process running trials, made once by `_start_trial_worker`


def _start_trial_worker(make_policy, threads: int) -> None:
    global _WORKER_POLICY
    from fusionnav.policy import set_torch_threads

    _WORKER_POLICY = make_policy()
    set_torch_threads(threads)


def _one_trial(task: tuple) -> tuple[str, dict | None, TrialResult]:
    """(the worker policy's name, its backend, the trial's result)."""
    family, seed, modality, params, camera, sensor, robot, time_limit_factor = task
    summary = run_trials(
        _WORKER_POLICY,
        family,
        1,
        seed,
        modality,
        None,
        params,
        camera,
        sensor,
        robot,
        time_limit_factor,
        plot_trials=0,
        progress=False,
    )
    return summary.policy, summary.backend, summary.results[0]


def run_trials_in_processes(
    make_policy,
    workers: int,
    family: str,
    trials: int,
    seed_start: int = TRIAL_SEED_START,
    modality: str = "fused",
    out_dir: str | Path | None = None,
    world: WorldParams | dict | None = None,
    camera: CameraParams | None = None,
    sensor: SensorParams | None = None,
    robot: RobotParams | None = None,
    time_limit_factor: float = 1.5,
    policy_name: str | None = None,
    plot_trials: int = 12,
    progress: bool = True,
    threads: int = 1,
) -> TrialSummary:
    """`run_trials` with the trials spread over `workers` processes, each driving its own copy of
    the policy that `make_policy()` (a picklable, module-level callable, e.g. a functools.partial
    of `load_policy`) makes. Every trial depends only on its seed, so the results are those of
    `run_trials`, trial for trial."""
    from fusionnav.parallel import child_environment, run_side_by_side

    params, camera, sensor, robot, settings = trial_settings(
        family, trials, seed_start, modality, world, camera, sensor, robot, time_limit_factor
    )
    started = time.perf_counter()
    seeds = range(seed_start, seed_start + trials)
    tasks = [(family, seed, modality, params, camera, sensor, robot, time_limit_factor) for seed in seeds]
    by_seed: dict[int, TrialResult] = {}
    name, backend = policy_name, None
    bar = tqdm(total=trials, unit="trial", desc=f"navigate {family} {modality}", disable=not progress)
    with child_environment(LP_NUM_THREADS="1"):  # one Mesa thread per renderer: the workers share the cores
        for _, (worker_name, backend, result) in run_side_by_side(
            _one_trial, tasks, workers, _start_trial_worker, (make_policy, threads)
        ):
            name, by_seed[result.seed] = name or worker_name, result
            bar.update()
            bar.set_postfix(success=f"{sum(r.success for r in by_seed.values())}/{len(by_seed)}", refresh=False)
    bar.close()
    results = [by_seed[seed] for seed in seeds]
    summary = TrialSummary(
        family, modality, name, seed_start, results, settings, time.perf_counter() - started, backend=backend
    )
    if out_dir is not None:
        plotted = [_plotted(generate_world(family, r.seed, params, robot.radius_m), r) for r in results[:plot_trials]]
        write_trials(summary, out_dir, plotted)
    return summary


def paired_comparison(a: dict[int, bool], b: dict[int, bool]) -> tuple[int, int, float]:
    """Two policies' successes by world seed, on the same worlds: (worlds only `a` succeeded in,
    only `b`, McNemar's exact two-sided p)."""
    if sorted(a) != sorted(b):
        raise ValueError("the two sets of trials are not on the same worlds")
    only_a = sum(a[seed] and not b[seed] for seed in a)
    only_b = sum(b[seed] and not a[seed] for seed in a)
    return only_a, only_b, mcnemar_exact_p(only_a, only_b)


def successes_by_seed(trials_json: dict) -> dict[int, bool]:
    """{seed: reached the goal} from a trials.json."""
    return {r["seed"]: r["outcome"] == GOAL for r in trials_json["results"]}


def write_trials(summary: TrialSummary, out_dir: str | Path, plotted: list[tuple]) -> dict:
    """trials.json, trials.csv and paths.png in `out_dir`; returns their paths."""
    from fusionnav.sim.plots import save_trial_paths

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = {"json": out_dir / "trials.json", "csv": out_dir / "trials.csv", "paths": out_dir / "paths.png"}
    write_json_atomic(files["json"], summary.to_json(), indent=1)
    with atomic_path(files["csv"]) as tmp, open(tmp, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=CSV_FIELDS)
        writer.writeheader()
        for r in summary.results:
            writer.writerow(r.row())
    if plotted:
        save_trial_paths(plotted, files["paths"], summary.line())
    else:
        files.pop("paths")
    summary.files = {k: str(v) for k, v in files.items()}
    return summary.files
