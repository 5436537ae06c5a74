"""The world model: what a generated world holds, for the renderer, the collision check and the planner.

A world is a corridor drawn along a centreline polyline: walls on both sides, a wall behind the
start and one after the goal line, obstacles standing in it (`Obstacle`: a collision footprint and
the `Geom`s the renderer draws), and (in the known family) people walking to and fro across it
(`Walker`). `fusionnav.sim.worlds` generates them; `fusionnav.sim.world_params` holds the ranges,
`fusionnav.sim.obstacles` the obstacle catalogue.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from fusionnav.robot.kinematics import Pose
from fusionnav.sim.geometry import Box, Capsule, ShapeSet
from fusionnav.sim.obstacles import Geom, Obstacle
from fusionnav.sim.world_params import GOAL_OFFSET_M, LAB_BENCH_DEPTH_M, ROBOT_RADIUS_M, WALL_THICKNESS_M, WorldParams

# the settings of the route's cost that `World.plan` takes by name (m, all 0 by default); what each does:
# `fusionnav.sim.planning` (here, not there, so that reading them needs no scipy)
ROUTE_SETTINGS = ("obstacle_shadow_m", "obstacle_berth_m", "person_berth_m", "approach_m", "walker_approach_m")


@dataclass
class Walker:
    """A person walking to and fro along a → b at constant speed; drawn from body-frame geoms."""

    a: tuple[float, float]
    b: tuple[float, float]
    speed_mps: float
    phase: float  # 0..1 of the round trip at t = 0
    radius_m: float
    yaw: float  # the way the person faces (rad); geoms are in the body frame, x forward
    geoms: list[Geom]

    def position(self, time_s: float) -> tuple[float, float]:
        length = math.dist(self.a, self.b)
        if length < 1e-9:
            return self.a
        cycle = (time_s * self.speed_mps / (2 * length) + self.phase) % 1.0
        frac = 2 * cycle if cycle < 0.5 else 2 * (1 - cycle)
        return (self.a[0] + frac * (self.b[0] - self.a[0]), self.a[1] + frac * (self.b[1] - self.a[1]))


@dataclass
class Appearance:
    """Textures, colours and light of one world (read by the renderer, stored in episode metadata)."""

    style: str  # "office" or "lab"
    wall_rgb: tuple[tuple[float, float, float], tuple[float, float, float]]
    floor_rgb: tuple[tuple[float, float, float], tuple[float, float, float]]
    ceiling_rgb: tuple[float, float, float]
    backdrop_rgb: tuple[tuple[float, float, float], tuple[float, float, float]]  # lab: tiled wall behind the benches
    light_intensity: float
    light_dir: tuple[float, float, float]
    wall_height_m: float


@dataclass
class World:
    """One generated world. Coordinates are metres in the global frame, z up, floor at z = 0."""

    family: str
    seed: int
    params: WorldParams
    centerline: np.ndarray  # (P, 2) corridor centreline from the start wall to the end wall
    width_m: float
    walls: list[Box]
    backdrop: list[Box]  # decoration behind the walls (lab: tiled walls behind the benches); never reached
    obstacles: list[Obstacle]
    walkers: list[Walker]
    start: Pose
    goal: tuple[tuple[float, float], tuple[float, float]]  # the goal line's two ends
    appearance: Appearance
    attempts: int = 1  # how many draws it took to get a passable world
    _plans: dict = field(default_factory=dict, repr=False, compare=False)
    goal_offset_m = GOAL_OFFSET_M  # the goal line lies this far before the end wall (a class constant)

    @cached_property
    def static_shapes(self) -> ShapeSet:
        """Walls and standing obstacles: what the robot can hit, apart from walkers."""
        return ShapeSet(list(self.walls) + [s for o in self.obstacles for s in o.footprint])

    @cached_property
    def planning_shapes(self) -> ShapeSet:
        """Static shapes plus the whole strip each walker sweeps: what the demonstrator keeps away from."""
        sweeps = [Capsule(*w.a, *w.b, w.radius_m) for w in self.walkers]
        return ShapeSet(list(self.static_shapes.shapes) + sweeps)

    def walker_positions(self, time_s: float) -> np.ndarray:
        return np.array([w.position(time_s) for w in self.walkers], dtype=np.float64).reshape(-1, 2)

    def clearance(self, x_m: float, y_m: float, time_s: float) -> float:
        """Distance (m) from a point to the nearest wall, obstacle or walker at `time_s` (negative inside)."""
        best = self.static_shapes.distance_at(x_m, y_m)
        for w in self.walkers:
            px, py = w.position(time_s)
            best = min(best, math.hypot(x_m - px, y_m - py) - w.radius_m)
        return best

    def is_clear(self, x_m: float, y_m: float, time_s: float, needed_m: float) -> bool:
        """Whether `clearance(x, y, t) >= needed_m`, answered from the planner's clearance map where it
        can be (distances change by at most the step, so the map bounds them) and exactly elsewhere."""
        for w in self.walkers:
            px, py = w.position(time_s)
            if math.hypot(x_m - px, y_m - py) - w.radius_m < needed_m:
                return False
        if self._plans:
            plan = next(iter(self._plans.values()))
            index = plan.cell_index(x_m, y_m)
            if index >= 0:
                nearest = plan.cell_centre(index)
                bound = plan.clearance.flat[index] - math.hypot(x_m - nearest[0], y_m - nearest[1]) - 1e-6
                if bound >= needed_m:  # the map's shapes include every static one
                    return True
        return self.static_shapes.distance_at(x_m, y_m) >= needed_m

    @property
    def length_m(self) -> float:
        return float(np.sum(np.linalg.norm(np.diff(self.centerline, axis=0), axis=1)))

    @property
    def goal_direction(self) -> tuple[float, float]:
        d = self.centerline[-1] - self.centerline[-2]
        d = d / np.linalg.norm(d)
        return float(d[0]), float(d[1])

    def bounds(self, margin_m: float = 0.5) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) around the corridor and its walls."""
        reach = (
            self.width_m / 2
            + WALL_THICKNESS_M
            + (LAB_BENCH_DEPTH_M + WALL_THICKNESS_M if self.backdrop else 0.0)
            + margin_m
        )
        lo, hi = self.centerline.min(axis=0) - reach, self.centerline.max(axis=0) + reach
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def summary(self) -> dict:
        """What episode metadata and trial results record about the world."""
        return {
            "family": self.family,
            "seed": self.seed,
            "length_m": round(self.length_m, 3),
            "width_m": round(self.width_m, 3),
            "turns": len(self.centerline) - 2,
            "obstacles": [o.kind for o in self.obstacles],
            "walkers": len(self.walkers),
            "light_intensity": round(self.appearance.light_intensity, 3),
            "attempts": self.attempts,
        }

    def plan(self, robot_radius_m: float = ROBOT_RADIUS_M, **route: float):
        """The route planner's view of this world for a robot disc, computed once per radius and route
        settings (ROUTE_SETTINGS, by name; `fusionnav.sim.planning` says what each does)."""
        from fusionnav.sim.planning import plan_world

        key = tuple(round(float(v), 6) for v in (robot_radius_m, *(route.get(n, 0.0) for n in ROUTE_SETTINGS)))
        if key not in self._plans:
            self._plans[key] = plan_world(self, robot_radius_m, **route)
        return self._plans[key]
