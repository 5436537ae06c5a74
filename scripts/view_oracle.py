"""Can the demonstrator's command be learnt from the geometry in view, and would that drive?

A regressor (scikit-learn's gradient boosting) is trained on the exact geometry in the camera's
field of view instead of images: for each of 35 rays across ±34°, how far the robot disc could
drive straight along it before touching a wall, an obstacle or a walker's strip (up to 6 m). It
learns the demonstrator's labels from N known-family demonstrations (recording seeds 0..N-1,
mirrored like the quick profile's training data), is scored on held-out demonstrations
(explained variance), and then drives, without rendering, the same tuning worlds as
`scripts/drive_study.py` (seeds from 1,100,000).

If it drives where the nets do not, the labels are learnable from one view and what is missing is
the nets' reading of the geometry from pixels; if it fails too, the labels themselves are the
problem.

    .venv/bin/python scripts/view_oracle.py                       # the route demonstrator (default)
    .venv/bin/python scripts/view_oracle.py --steering free_space --episodes 60 --trials 50
"""

from __future__ import annotations

import argparse
import os
import sys
from collections import Counter

import numpy as np

# one predict per control step: OpenMP's thread team costs more than it saves there (about 10x slower on a
# loaded 2-core host), so the regressor runs on one thread unless told otherwise
os.environ.setdefault("OMP_NUM_THREADS", "1")

SHORT_WORLDS = {
    "known": {"length_m": [5.0, 7.0], "turns": [0, 1]},
    "unknown": {"length_m": [5.0, 7.0], "turns": [1, 1]},
}
CELLS = (("known", "short"), ("known", "full"), ("unknown", "short"), ("unknown", "full"))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steering", default="route", help="the demonstrator's steering (route, free_space, progress)")
    parser.add_argument("--episodes", type=int, default=60, help="known-family demonstrations to learn from")
    parser.add_argument("--trials", type=int, default=50, help="closed-loop worlds per cell")
    parser.add_argument("--seed-start", type=int, default=1_100_000, help="first trial seed (tuning block)")
    parser.add_argument(
        "--view",
        choices=("disc", "camera"),
        default="disc",
        help="disc: how far the robot disc could drive along each ray (it also feels what stands beside the "
        "robot, out of the camera's view, and a walker's whole strip); camera: how far each thin ray from the "
        "camera travels before it meets a wall, an obstacle or a person where they are at that moment, what a "
        "depth image's column shows (nothing outside ±34°, no walker's strip)",
    )
    parser.add_argument(
        "--full-share",
        type=float,
        default=0.0,
        help="share of the demonstrations recorded in the known family's full-length default worlds instead of "
        "the short ones (the last ones, so held-out episodes are full-length too)",
    )
    args = parser.parse_args(argv)
    if not 0 <= args.full_share <= 1:
        parser.error(f"--full-share must be within 0-1, got {args.full_share}")

    from sklearn.ensemble import HistGradientBoostingRegressor
    from sklearn.metrics import explained_variance_score
    from tqdm import tqdm

    from fusionnav.sim.demonstrator import Demonstrator, DemonstratorParams
    from fusionnav.sim.failures import classify_failure
    from fusionnav.sim.record import RecordSettings, drive_demonstrator
    from fusionnav.sim.robot import RUNNING, SimulatedRobot, time_limit_s
    from fusionnav.sim.seeds import HEADLINE_SEED_START, TUNING_SEED_START
    from fusionnav.sim.worlds import generate_world, world_params

    if not TUNING_SEED_START <= args.seed_start <= HEADLINE_SEED_START - args.trials:
        parser.error(f"trials must stay in the tuning block {TUNING_SEED_START:,}-{HEADLINE_SEED_START - 1:,}")
    demonstrator = DemonstratorParams(steering=args.steering, noise_probability=0.04)
    eye = DemonstratorParams(view_half_angle_deg=34.0, view_rays=35, view_range_m=6.0)
    settings = RecordSettings(
        family="known", world=world_params("known", SHORT_WORLDS["known"]), demonstrator=demonstrator
    )
    full_settings = RecordSettings(family="known", world=world_params("known"), demonstrator=demonstrator)
    first_full = args.episodes - int(round(args.full_share * args.episodes))
    seen = camera_rays if args.view == "camera" else (lambda view, pose, time_s: view.free_distances(pose)[1])
    rays, labels, episode = [], [], []
    for seed in tqdm(range(args.episodes), desc="demonstrations", unit="episode"):
        recording = full_settings if seed >= first_full else settings
        world = generate_world("known", seed, recording.world)
        run = drive_demonstrator(world, recording, seed)
        view = Demonstrator(world, eye, settings.robot)
        for pose, time_s, label in zip(run.poses, run.times_s, run.labels_radps):
            free = seen(view, pose, time_s)
            rays += [free, free[::-1]]  # and its mirror image, label negated
            labels += [label, -label]
            episode += [seed, seed]
    rays, labels, episode = np.array(rays), np.array(labels), np.array(episode)
    held_out = episode >= int(args.episodes * 0.8)
    fit = HistGradientBoostingRegressor(max_iter=300, random_state=0).fit(rays[~held_out], labels[~held_out])
    print(
        f"{args.steering} labels, {len(labels) // 2} frames: explained variance from the view "
        f"{explained_variance_score(labels[~held_out], fit.predict(rays[~held_out])):.2f} on training episodes, "
        f"{explained_variance_score(labels[held_out], fit.predict(rays[held_out])):.2f} on held-out ones"
    )
    policy = HistGradientBoostingRegressor(max_iter=300, random_state=0).fit(rays, labels)
    for family, length in CELLS:
        params = world_params(family, SHORT_WORLDS[family] if length == "short" else None)
        outcomes = Counter()
        for seed in range(args.seed_start, args.seed_start + args.trials):
            world = generate_world(family, seed, params)
            robot = SimulatedRobot(world, settings.robot, time_limit_s(world, settings.robot))
            view = Demonstrator(world, eye, settings.robot)
            while robot.status == RUNNING:
                robot.step(float(policy.predict(seen(view, robot.pose, robot.time_s)[None])[0]))
            outcomes[classify_failure(world, robot.status, robot.path_array(), robot.time_s, 0) or "goal"] += 1
        failures = ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items()) if k != "goal") or "none"
        print(f"  drives {family} {length}: {outcomes['goal']}/{args.trials} goals (failures: {failures})", flush=True)
    return 0


CAMERA_FORWARD_M = 0.1  # the simulated D415 sits this far ahead of the robot's centre
RAY_STEP_M = 0.02
SURFACE_M = 0.03  # a thin ray has met a surface where the nearest one is closer than this


_STATIC_MAP: list = [None, None]  # [world, its clearance grid of walls and obstacles only], the last world asked


def _static_clearance(world, plan) -> np.ndarray:
    """The plan's clearance grid without the walkers' strips (walls and standing obstacles only)."""
    if _STATIC_MAP[0] is not world:
        ny, nx = plan.shape
        gx, gy = np.meshgrid(
            plan.origin[0] + np.arange(nx) * plan.resolution_m, plan.origin[1] + np.arange(ny) * plan.resolution_m
        )
        inside = np.isfinite(plan.clearance)
        grid = np.full(plan.shape, -np.inf, dtype=np.float32)
        grid[inside] = world.static_shapes.distance(np.stack([gx[inside], gy[inside]], axis=1))
        _STATIC_MAP[:] = [world, grid]
    return _STATIC_MAP[1]


def camera_rays(view, pose, time_s: float) -> np.ndarray:
    """(35,) m: how far a thin ray from the camera travels along each bearing in view before it meets a
    wall, an obstacle or a person where they are at `time_s` (capped at the view range): what the camera
    can see in one frame."""
    import math

    plan, p, world = view.plan, view.params, view.world
    bearings = np.radians(np.linspace(-p.view_half_angle_deg, p.view_half_angle_deg, p.view_rays))
    steps = np.arange(1, int(p.view_range_m / RAY_STEP_M) + 1) * RAY_STEP_M
    x0 = pose.x_m + CAMERA_FORWARD_M * math.cos(pose.theta_rad)
    y0 = pose.y_m + CAMERA_FORWARD_M * math.sin(pose.theta_rad)
    angles = pose.theta_rad + bearings
    ix = np.rint((x0 + np.cos(angles)[:, None] * steps - plan.origin[0]) / plan.resolution_m).astype(np.int64)
    iy = np.rint((y0 + np.sin(angles)[:, None] * steps - plan.origin[1]) / plan.resolution_m).astype(np.int64)
    inside = (ix >= 0) & (ix < plan.shape[1]) & (iy >= 0) & (iy < plan.shape[0])
    static = _static_clearance(world, plan)
    clearance = np.where(inside, static[np.clip(iy, 0, plan.shape[0] - 1), np.clip(ix, 0, plan.shape[1] - 1)], -np.inf)
    blocked = clearance < SURFACE_M
    first = np.where(blocked.any(axis=1), blocked.argmax(axis=1), len(steps))
    free = np.minimum(steps[np.maximum(first - 1, 0)], p.view_range_m)
    for walker, (px, py) in zip(world.walkers, world.walker_positions(time_s)):  # a disc where the person is now
        along = np.cos(angles) * (px - x0) + np.sin(angles) * (py - y0)
        across2 = (px - x0) ** 2 + (py - y0) ** 2 - along**2
        hit = (across2 < walker.radius_m**2) & (along > 0)
        reach = along - np.sqrt(np.maximum(walker.radius_m**2 - across2, 0.0))
        free = np.where(hit, np.minimum(free, np.maximum(reach, 0.0)), free)
    return free


if __name__ == "__main__":
    sys.exit(main())
