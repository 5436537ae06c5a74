"""Procedural, seeded worlds: office corridors (`known`) and narrow lab lanes (`unknown`).

A world is a corridor drawn along a centreline polyline: walls on both sides, a wall behind the
start and one after the goal line, obstacles standing in it, and (in the known family) people
walking to and fro across it. `generate_world(family, seed)` always returns the same world for
the same family, seed and parameters, and only returns worlds that the robot disc can drive
through (see `fusionnav.sim.planning`); a draw without a passable route is redrawn.

The two families share no layout, obstacle shape or texture style:

- known: 90° turns, 1.4–2.2 m wide, tall painted walls with speckled paint, tiled floors,
  cardboard boxes, bins, chairs and people (standing or walking across).
- unknown: 25–50° bends, 1.1–1.4 m wide, lanes between waist-high lab benches with tiled walls
  behind them, epoxy floors, traffic cones, carts, stools, drums and exercise balls.

Split by concern: `world_params` (the ranges, the families' defaults, overrides), `world` (what
a world holds), `obstacles` (the obstacle catalogue) and this module, the layout and the generator.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from fusionnav.errors import UserError
from fusionnav.robot.kinematics import Pose
from fusionnav.sim.geometry import Box
from fusionnav.sim.obstacles import OBSTACLE_KINDS, Geom, Obstacle, jitter, lateral_extent, person_geoms, pick, place
from fusionnav.sim.world import Appearance, Walker, World
from fusionnav.sim.world_params import (
    FAMILIES,
    FAMILY_DEFAULTS,
    GOAL_OFFSET_M,
    LAB_BENCH_DEPTH_M,
    ROBOT_RADIUS_M,
    START_OFFSET_M,
    WALL_THICKNESS_M,
    WorldParams,
    check_family,
    parse_overrides,
    world_params,
)

# What `from fusionnav.sim.worlds import ...` offered before the split, still offered (the names' homes
# are world_params, world and obstacles).
__all__ = [
    "FAMILIES",
    "FAMILY_DEFAULTS",
    "GOAL_OFFSET_M",
    "LAB_BENCH_DEPTH_M",
    "MAX_ATTEMPTS",
    "OBSTACLE_KINDS",
    "ROBOT_RADIUS_M",
    "START_OFFSET_M",
    "WALL_THICKNESS_M",
    "Appearance",
    "Geom",
    "Obstacle",
    "Walker",
    "World",
    "WorldParams",
    "check_family",
    "generate_world",
    "parse_overrides",
    "world_params",
]


def _centerline(rng, params: WorldParams, width: float) -> np.ndarray:
    length = rng.uniform(*params.length_m)
    max_turns = int(min(params.turns[1], length // params.min_segment_m - 1))
    turns = int(rng.integers(params.turns[0], max(params.turns[0], max_turns) + 1))
    spare = length - (turns + 1) * params.min_segment_m
    segments = params.min_segment_m + spare * rng.dirichlet(np.ones(turns + 1))
    heading, points = 0.0, [np.zeros(2)]
    for i, seg in enumerate(segments):
        if i > 0:
            heading += math.radians(rng.uniform(*params.turn_angle_deg)) * (1 if rng.random() < 0.5 else -1)
        points.append(points[-1] + seg * np.array([math.cos(heading), math.sin(heading)]))
    return np.array(points)


def _segments_distance(p, q, r, s) -> float:
    def point_seg(a, b, c):
        ab = c - b
        t = np.clip(np.dot(a - b, ab) / max(np.dot(ab, ab), 1e-12), 0, 1)
        return float(np.linalg.norm(a - (b + t * ab)))

    return min(point_seg(p, r, s), point_seg(q, r, s), point_seg(r, p, q), point_seg(s, p, q))


def _overlaps_itself(line: np.ndarray, width: float) -> bool:
    clearance = width + 2 * WALL_THICKNESS_M + 0.4
    n = len(line) - 1
    return any(
        _segments_distance(line[i], line[i + 1], line[j], line[j + 1]) < clearance
        for i in range(n)
        for j in range(i + 2, n)
    )


def _offset_polyline(line: np.ndarray, offset: float) -> np.ndarray:
    """The polyline moved sideways by `offset` (m, + to the left), with mitred corners."""
    dirs = np.diff(line, axis=0)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    normals = np.stack([-dirs[:, 1], dirs[:, 0]], axis=1)
    out = [line[0] + normals[0] * offset]
    for k in range(1, len(line) - 1):
        n_a, n_b = normals[k - 1], normals[k]
        out.append(line[k] + (n_a + n_b) / (1 + n_a @ n_b) * offset)
    out.append(line[-1] + normals[-1] * offset)
    return np.array(out)


def _wall_boxes(line: np.ndarray, offset: float, thickness: float) -> list[Box]:
    boxes = []
    for side in (1, -1):
        poly = _offset_polyline(line, side * (offset + thickness / 2))
        for a, b in zip(poly[:-1], poly[1:]):
            d = b - a
            length = float(np.linalg.norm(d))
            centre = (a + b) / 2
            boxes.append(
                Box(
                    float(centre[0]),
                    float(centre[1]),
                    length / 2 + thickness / 2,
                    thickness / 2,
                    math.atan2(d[1], d[0]),
                )
            )
    return boxes


def _end_wall(point: np.ndarray, direction: np.ndarray, outward: float, half_width: float) -> Box:
    centre = point + direction * outward * WALL_THICKNESS_M / 2
    return Box(
        float(centre[0]),
        float(centre[1]),
        WALL_THICKNESS_M / 2,
        half_width + WALL_THICKNESS_M,
        math.atan2(direction[1], direction[0]),
    )


def _along(line: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Point, unit direction and segment index at arc length s along the polyline."""
    seg_len = np.linalg.norm(np.diff(line, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    i = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg_len) - 1))
    d = (line[i + 1] - line[i]) / seg_len[i]
    return line[i] + d * (s - cum[i]), d, i


def _appearance(rng, family: str, params: WorldParams) -> Appearance:
    light = float(rng.uniform(*params.light_intensity))
    tilt = rng.uniform(-0.5, 0.5, size=2)
    light_dir = (float(tilt[0]), float(tilt[1]), -1.0)
    height = float(rng.uniform(*params.wall_height_m))
    if family == "known":
        paint = pick(
            rng,
            [
                (0.88, 0.84, 0.74),
                (0.92, 0.92, 0.90),
                (0.72, 0.78, 0.82),
                (0.78, 0.84, 0.74),
                (0.85, 0.76, 0.66),
                (0.70, 0.70, 0.72),
            ],
        )
        tile = pick(rng, [(0.55, 0.55, 0.55), (0.45, 0.40, 0.35), (0.35, 0.38, 0.45), (0.62, 0.58, 0.50)])
        return Appearance(
            "office",
            (jitter(rng, paint), jitter(rng, paint, 0.12)),
            (jitter(rng, tile), jitter(rng, tile, 0.1)),
            (0.93, 0.93, 0.93),
            ((0, 0, 0), (0, 0, 0)),
            light,
            light_dir,
            height,
        )
    bench = pick(rng, [(0.25, 0.40, 0.65), (0.85, 0.85, 0.82), (0.55, 0.60, 0.58), (0.70, 0.35, 0.20)])
    epoxy = pick(rng, [(0.35, 0.50, 0.40), (0.50, 0.50, 0.48), (0.30, 0.35, 0.45)])
    tiles = pick(rng, [(0.95, 0.95, 0.95), (0.80, 0.88, 0.92), (0.90, 0.88, 0.80)])
    return Appearance(
        "lab",
        (jitter(rng, bench), (0.95, 0.95, 0.95)),
        (jitter(rng, epoxy), jitter(rng, epoxy, 0.15)),
        (0.80, 0.80, 0.82),
        (tiles, (0.45, 0.45, 0.48)),
        light,
        light_dir,
        height,
    )


def _draw_world(rng, family: str, seed: int, params: WorldParams) -> World | None:
    """One random draw; None when the layout folds onto itself."""
    width = float(rng.uniform(*params.width_m))
    line = _centerline(rng, params, width)
    if _overlaps_itself(line, width):
        return None
    dirs = np.diff(line, axis=0)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    walls = _wall_boxes(line, width / 2, WALL_THICKNESS_M)
    walls.append(_end_wall(line[0], dirs[0], -1, width / 2))
    walls.append(_end_wall(line[-1], dirs[-1], 1, width / 2))
    backdrop = []
    if family == "unknown":  # the lab's tiled walls, 0.6 m behind the benches all round
        extended = line.copy()
        extended[0] -= dirs[0] * (LAB_BENCH_DEPTH_M + WALL_THICKNESS_M)
        extended[-1] += dirs[-1] * (LAB_BENCH_DEPTH_M + WALL_THICKNESS_M)
        backdrop = _wall_boxes(extended, width / 2 + LAB_BENCH_DEPTH_M, WALL_THICKNESS_M)
        backdrop.append(_end_wall(line[0] - dirs[0] * LAB_BENCH_DEPTH_M, dirs[0], -1, width / 2 + LAB_BENCH_DEPTH_M))
        backdrop.append(_end_wall(line[-1] + dirs[-1] * LAB_BENCH_DEPTH_M, dirs[-1], 1, width / 2 + LAB_BENCH_DEPTH_M))
    total = float(np.sum(np.linalg.norm(np.diff(line, axis=0), axis=1)))
    seg_len = np.linalg.norm(np.diff(line, axis=0), axis=1)
    corners = np.cumsum(seg_len)[:-1]

    goal_s = total - GOAL_OFFSET_M
    gp, gd, _ = _along(line, goal_s)
    gn = np.array([-gd[1], gd[0]])
    goal = (tuple(map(float, gp + gn * width / 2)), tuple(map(float, gp - gn * width / 2)))

    sp, sd, _ = _along(line, START_OFFSET_M)
    sn = np.array([-sd[1], sd[0]])
    start_xy = sp + sn * rng.uniform(-1, 1) * params.start_lateral_jitter_m
    start_heading = math.atan2(sd[1], sd[0]) + math.radians(rng.uniform(-1, 1) * params.start_heading_jitter_deg)
    start = Pose(float(start_xy[0]), float(start_xy[1]), start_heading)

    obstacles, walkers = [], []
    lo, hi = START_OFFSET_M + params.start_clear_m, goal_s - params.goal_clear_m
    count = int(rng.poisson(params.obstacle_density_per_m * max(hi - lo, 0.0)))
    placed_s: list[float] = []
    for _ in range(count):
        for _try in range(20):
            s = float(rng.uniform(lo, hi)) if hi > lo else lo
            if all(abs(s - t) >= params.obstacle_spacing_m for t in placed_s) and all(
                abs(s - c) >= width / 2 + 0.5 for c in corners
            ):
                break
        else:
            continue
        point, d, _ = _along(line, s)
        normal = np.array([-d[1], d[0]])
        walker_ok = width >= 2 * 0.25 + params.min_gap_m + 0.35
        if params.walker_fraction > 0 and walker_ok and rng.random() < params.walker_fraction:
            radius, geoms = person_geoms(rng)
            side = 1 if rng.random() < 0.5 else -1
            outer = side * (width / 2 - radius - 0.03)
            inner = side * (-width / 2 + params.min_gap_m + 0.1 + radius)
            a, b = point + normal * outer, point + normal * inner
            walkers.append(
                Walker(
                    tuple(map(float, a)),
                    tuple(map(float, b)),
                    float(rng.uniform(*params.walker_speed_mps)),
                    float(rng.random()),
                    radius,
                    math.atan2(normal[1], normal[0]),
                    geoms,
                )
            )
            placed_s.append(s)
            continue
        if not params.obstacle_kinds:
            continue
        kind = pick(rng, params.obstacle_kinds)
        footprint, geoms = OBSTACLE_KINDS[kind](rng)
        rel_yaw = (
            float(rng.uniform(-0.35, 0.35)) if isinstance(footprint[0], Box) else float(rng.uniform(-math.pi, math.pi))
        )
        yaw = math.atan2(d[1], d[0]) + rel_yaw
        extent = lateral_extent(
            [replace(f, yaw=rel_yaw) if isinstance(f, Box) else f for f in footprint], np.array([1.0, 0.0])
        )
        half, gap = width / 2, params.min_gap_m
        left_hi, right_lo = half - extent - gap, -half + extent + gap  # gap left of it / right of it
        ranges = [(r0, r1) for r0, r1 in ((-half + extent, left_hi), (right_lo, half - extent)) if r1 >= r0]
        if not ranges:
            continue
        spans = np.array([r1 - r0 for r0, r1 in ranges]) + 1e-6
        r0, r1 = ranges[int(rng.choice(len(ranges), p=spans / spans.sum()))]
        u = float(rng.uniform(r0, r1))
        centre = point + normal * u
        fp, gs = place(footprint, geoms, float(centre[0]), float(centre[1]), yaw)
        obstacles.append(Obstacle(kind, fp, gs))
        placed_s.append(s)

    return World(
        family,
        seed,
        params,
        line,
        width,
        walls,
        backdrop,
        obstacles,
        walkers,
        start,
        goal,
        _appearance(rng, family, params),
    )


MAX_ATTEMPTS = 60


def generate_world(
    family: str, seed: int, params: WorldParams | None = None, robot_radius_m: float = ROBOT_RADIUS_M
) -> World:
    """The world of `family` and `seed`: deterministic, and always passable for the robot disc.

    Raises UserError when no passable world can be drawn with these parameters.
    """
    check_family(family)
    params = params or FAMILY_DEFAULTS[family]
    params.validate(robot_radius_m)
    if not (isinstance(seed, (int, np.integer)) and seed >= 0):
        raise UserError(f"world seed must be a non-negative integer, got {seed!r}")
    rng = np.random.default_rng([int(seed), FAMILIES.index(family), 0])
    for attempt in range(1, MAX_ATTEMPTS + 1):
        world = _draw_world(rng, family, int(seed), params)
        if world is None:
            continue
        world.attempts = attempt
        if world.plan(robot_radius_m).passable:
            return world
    raise UserError(
        f"no passable {family} world found for seed {seed} in {MAX_ATTEMPTS} draws; "
        "the world parameters leave too little room (widen width_m or lower obstacle_density_per_m)"
    )
