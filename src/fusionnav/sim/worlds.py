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

Every range a world is drawn from is a `WorldParams` field; `world_params(family, overrides)`
gives a family's defaults with some of them changed, and refuses impossible ones.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from functools import cached_property

import numpy as np

from fusionnav.errors import UserError
from fusionnav.robot.kinematics import Pose
from fusionnav.sim.geometry import Box, Capsule, Circle, ShapeSet
from fusionnav.sim.robot import RobotParams

FAMILIES = ("known", "unknown")
WALL_THICKNESS_M = 0.1
START_OFFSET_M = 0.5  # the robot starts this far along the centreline from the wall behind it
GOAL_OFFSET_M = 0.6  # the goal line lies this far before the wall at the corridor's end
ROBOT_RADIUS_M = RobotParams.radius_m  # the default robot disc; the passability check takes the real one
LAB_BENCH_DEPTH_M = 0.6  # lab lanes: from the bench fronts to the tiled wall behind them


@dataclass(frozen=True)
class WorldParams:
    """The ranges one family's worlds are drawn from; (low, high) pairs are sampled uniformly."""

    length_m: tuple[float, float]  # centreline length from the start wall to the end wall
    width_m: tuple[float, float]  # wall to wall
    turns: tuple[int, int]  # how many corners
    turn_angle_deg: tuple[float, float]  # how sharp each corner is (sign drawn at random)
    min_segment_m: float  # shortest straight stretch between corners
    obstacle_density_per_m: float  # expected obstacles per metre of corridor
    obstacle_spacing_m: float  # least distance along the corridor between two obstacles
    obstacle_kinds: tuple[str, ...]  # names from OBSTACLE_KINDS
    walker_fraction: float  # chance that an obstacle is a person walking across instead
    walker_speed_mps: tuple[float, float]
    min_gap_m: float  # every obstacle leaves a free gap at least this wide beside it
    start_clear_m: float  # no obstacle nearer than this to the start (along the corridor)
    goal_clear_m: float  # nor nearer than this to the goal line
    wall_height_m: tuple[float, float]
    light_intensity: tuple[float, float]  # diffuse light strength, 1 = bright
    start_heading_jitter_deg: float  # start heading drawn within ± this of the corridor's
    start_lateral_jitter_m: float  # start position drawn within ± this of the centreline

    def to_json(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    def with_overrides(self, overrides: dict | None) -> WorldParams:
        """A copy with some fields changed; values may be numbers, sequences or CLI strings ("1.2,1.6")."""
        if not overrides:
            return self
        known = {f.name: f for f in fields(self)}
        changes = {}
        for key, raw in overrides.items():
            if key not in known:
                raise UserError(f"unknown world parameter {key!r}; choose from {', '.join(known)}")
            changes[key] = _coerce(key, raw, getattr(self, key))
        params = replace(self, **changes)
        params.validate()
        return params

    def validate(self, robot_radius_m: float = ROBOT_RADIUS_M) -> None:
        """Raise UserError naming the first parameter that no world could satisfy."""
        for name in ("length_m", "width_m", "turns", "turn_angle_deg", "walker_speed_mps",
                     "wall_height_m", "light_intensity"):
            low, high = getattr(self, name)
            if not (math.isfinite(low) and math.isfinite(high)) or low > high or low < 0:
                raise UserError(f"world parameter {name} must be a range low,high with 0 <= low <= high, got {low},{high}")
        least_gap = 2 * robot_radius_m + 0.06
        if self.min_gap_m < least_gap:
            raise UserError(f"min_gap_m {self.min_gap_m:g} is too narrow for the robot disc "
                            f"(diameter {2 * robot_radius_m:g} m); use at least {least_gap:g}")
        if self.width_m[0] < self.min_gap_m:
            raise UserError(f"width_m {self.width_m[0]:g} is narrower than min_gap_m {self.min_gap_m:g}: "
                            "the robot could not pass; widen the corridor")
        if self.min_segment_m < self.width_m[1] + 1.0 - 1e-9:
            raise UserError(f"min_segment_m {self.min_segment_m:g} is too short for corridors up to "
                            f"{self.width_m[1]:g} m wide; use at least width + 1 = {self.width_m[1] + 1.0:g}")
        needed = (self.turns[0] + 1) * self.min_segment_m
        if self.length_m[0] < needed:
            raise UserError(f"length_m {self.length_m[0]:g} cannot hold {self.turns[0]} turns with segments of "
                            f"min_segment_m {self.min_segment_m:g}; use length_m >= {needed:g} or fewer turns")
        shortest = START_OFFSET_M + GOAL_OFFSET_M + 1.0
        if self.length_m[0] < shortest:
            raise UserError(f"length_m {self.length_m[0]:g} is too short; use at least {shortest:g}")
        if self.turn_angle_deg[1] > 90:
            raise UserError(f"turn_angle_deg {self.turn_angle_deg[1]:g} is sharper than 90°, which corridors here do not have")
        if self.obstacle_density_per_m < 0 or not math.isfinite(self.obstacle_density_per_m):
            raise UserError(f"obstacle_density_per_m must be >= 0, got {self.obstacle_density_per_m}")
        if self.obstacle_spacing_m <= 0:
            raise UserError(f"obstacle_spacing_m must be > 0, got {self.obstacle_spacing_m}")
        if not 0 <= self.walker_fraction <= 1:
            raise UserError(f"walker_fraction must be between 0 and 1, got {self.walker_fraction}")
        for kind in self.obstacle_kinds:
            if kind not in OBSTACLE_KINDS:
                raise UserError(f"unknown obstacle kind {kind!r}; choose from {', '.join(OBSTACLE_KINDS)}")
        if self.walker_fraction > 0 and self.walker_speed_mps[0] <= 0:
            raise UserError("walker_speed_mps must be > 0 when walker_fraction > 0")
        if self.start_heading_jitter_deg < 0 or self.start_lateral_jitter_m < 0:
            raise UserError("start jitters must be >= 0")
        if self.start_lateral_jitter_m > (self.width_m[0] - 2 * robot_radius_m) / 2 - 0.05:
            raise UserError(f"start_lateral_jitter_m {self.start_lateral_jitter_m:g} would start the robot "
                            "against a wall; use less than half the spare width")
        if self.wall_height_m[0] <= 0.45:
            raise UserError("wall_height_m must be above the camera (0.45 m or more)")


def _coerce(key: str, raw, current):
    try:
        if isinstance(current, tuple) and key == "obstacle_kinds":
            items = raw.split(",") if isinstance(raw, str) else list(raw)
            return tuple(s.strip() for s in items if s.strip())
        if isinstance(current, tuple):
            items = raw.split(",") if isinstance(raw, str) else (list(raw) if np.iterable(raw) else [raw])
            cast = int if isinstance(current[0], int) else float
            values = [cast(float(v)) for v in items]
            if len(values) == 1:
                values = values * 2
            if len(values) != 2:
                raise ValueError
            return tuple(values)
        return type(current)(float(raw))
    except (TypeError, ValueError):
        raise UserError(f"world parameter {key} takes {'a range low,high' if isinstance(current, tuple) else 'a number'}, "
                        f"got {raw!r}") from None


FAMILY_DEFAULTS = {
    "known": WorldParams(
        length_m=(8.0, 12.0), width_m=(1.4, 2.2), turns=(0, 2), turn_angle_deg=(90.0, 90.0),
        min_segment_m=3.2, obstacle_density_per_m=0.45, obstacle_spacing_m=1.8,
        obstacle_kinds=("box", "bin", "chair", "person"), walker_fraction=0.2, walker_speed_mps=(0.2, 0.4),
        min_gap_m=0.6, start_clear_m=1.5, goal_clear_m=0.6, wall_height_m=(2.2, 2.8),
        light_intensity=(0.45, 1.0), start_heading_jitter_deg=8.0, start_lateral_jitter_m=0.1),
    "unknown": WorldParams(
        length_m=(7.0, 10.0), width_m=(1.1, 1.4), turns=(1, 2), turn_angle_deg=(25.0, 50.0),
        min_segment_m=2.4, obstacle_density_per_m=0.5, obstacle_spacing_m=1.8,
        obstacle_kinds=("cone", "cart", "stool", "drum", "ball"), walker_fraction=0.0, walker_speed_mps=(0.2, 0.4),
        min_gap_m=0.6, start_clear_m=1.5, goal_clear_m=0.6, wall_height_m=(0.85, 0.95),
        light_intensity=(0.35, 0.9), start_heading_jitter_deg=8.0, start_lateral_jitter_m=0.08),
}


def check_family(family: str) -> str:
    if family not in FAMILIES:
        raise UserError(f"unknown world family {family!r}; choose 'known' (office corridors) or 'unknown' (lab lanes)")
    return family


def world_params(family: str, overrides: dict | None = None) -> WorldParams:
    """A family's default parameters, with `overrides` (field name -> value) applied and checked."""
    return FAMILY_DEFAULTS[check_family(family)].with_overrides(overrides)


def parse_overrides(items: list[str] | None) -> dict:
    """CLI `KEY=VALUE` strings -> {KEY: VALUE}; values are parsed by `WorldParams.with_overrides`."""
    overrides = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise UserError(f"world parameter {item!r} must look like KEY=VALUE, e.g. length_m=6 or width_m=1.2,1.6")
        overrides[key.strip()] = value.strip()
    return overrides


# --------------------------------------------------------------------------- world contents


@dataclass
class Geom:
    """One visual primitive for the renderer: MuJoCo geom type, size, position (m), yaw (rad), colour."""

    type: str  # box | cylinder | sphere | capsule | ellipsoid
    size: tuple[float, ...]  # MuJoCo's size convention (half extents, radius, half length)
    pos: tuple[float, float, float]
    yaw: float = 0.0
    rgba: tuple[float, float, float, float] = (0.5, 0.5, 0.5, 1.0)
    material: str | None = None


@dataclass
class Obstacle:
    """A standing object: what collides (footprint, world frame) and what is drawn (geoms, world frame)."""

    kind: str
    footprint: list  # Box | Circle
    geoms: list[Geom]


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
        reach = self.width_m / 2 + WALL_THICKNESS_M + (LAB_BENCH_DEPTH_M + WALL_THICKNESS_M if self.backdrop else 0.0) + margin_m
        lo, hi = self.centerline.min(axis=0) - reach, self.centerline.max(axis=0) + reach
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def summary(self) -> dict:
        """What episode metadata and trial results record about the world."""
        return {
            "family": self.family, "seed": self.seed, "length_m": round(self.length_m, 3),
            "width_m": round(self.width_m, 3), "turns": len(self.centerline) - 2,
            "obstacles": [o.kind for o in self.obstacles], "walkers": len(self.walkers),
            "light_intensity": round(self.appearance.light_intensity, 3), "attempts": self.attempts,
        }

    def plan(self, robot_radius_m: float = ROBOT_RADIUS_M):
        """The route planner's view of this world for a robot disc (computed once per radius)."""
        from fusionnav.sim.planning import plan_world

        key = round(float(robot_radius_m), 6)
        if key not in self._plans:
            self._plans[key] = plan_world(self, robot_radius_m)
        return self._plans[key]


# --------------------------------------------------------------------------- obstacle catalogue

_CARDBOARD = [(0.62, 0.46, 0.30), (0.70, 0.55, 0.38), (0.55, 0.40, 0.26)]
_CLOTHES = [(0.15, 0.20, 0.45), (0.55, 0.10, 0.12), (0.20, 0.35, 0.20), (0.30, 0.30, 0.32),
            (0.75, 0.65, 0.45), (0.10, 0.10, 0.12), (0.85, 0.85, 0.85)]
_SKIN = [(0.93, 0.78, 0.64), (0.78, 0.57, 0.42), (0.45, 0.30, 0.20)]


def _rgba(rgb, alpha=1.0):
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]), alpha)


def _pick(rng, options):
    return options[int(rng.integers(len(options)))]


def _jitter(rng, rgb, amount=0.06):
    return tuple(float(np.clip(c + rng.uniform(-amount, amount), 0, 1)) for c in rgb)


def _box(rng):
    hx, hy, h = rng.uniform(0.15, 0.33), rng.uniform(0.15, 0.33), rng.uniform(0.35, 0.7)
    colour = _jitter(rng, _pick(rng, _CARDBOARD))
    geoms = [Geom("box", (hx, hy, h / 2), (0, 0, h / 2), rgba=_rgba(colour))]
    if rng.random() < 0.35:  # a smaller box on top
        top = rng.uniform(0.2, 0.35)
        geoms.append(Geom("box", (hx * 0.6, hy * 0.6, top / 2), (0, 0, h + top / 2), yaw=rng.uniform(-0.2, 0.2),
                          rgba=_rgba(_jitter(rng, colour))))
    return [Box(0, 0, hx, hy)], geoms


def _bin(rng):
    r, h = rng.uniform(0.15, 0.22), rng.uniform(0.5, 0.85)
    colour = _pick(rng, [(0.35, 0.36, 0.38), (0.15, 0.30, 0.60), (0.20, 0.50, 0.25), (0.70, 0.70, 0.72)])
    rim = tuple(c * 0.6 for c in colour)
    return [Circle(0, 0, r)], [Geom("cylinder", (r, h / 2), (0, 0, h / 2), rgba=_rgba(colour)),
                               Geom("cylinder", (r * 1.04, 0.02), (0, 0, h - 0.02), rgba=_rgba(rim))]


def _chair(rng):
    half, seat_z, leg = 0.23, rng.uniform(0.42, 0.48), 0.015
    frame = _pick(rng, [(0.12, 0.12, 0.13), (0.55, 0.56, 0.58), (0.40, 0.26, 0.14)])
    cloth = _pick(rng, [(0.15, 0.20, 0.50), (0.50, 0.12, 0.12), (0.18, 0.18, 0.20), (0.25, 0.45, 0.30)])
    geoms = [Geom("box", (half, half, 0.03), (0, 0, seat_z), rgba=_rgba(cloth)),
             Geom("box", (0.025, half, 0.22), (-half + 0.025, 0, seat_z + 0.25), rgba=_rgba(cloth))]
    for sx in (-1, 1):
        for sy in (-1, 1):
            geoms.append(Geom("cylinder", (leg, seat_z / 2), (sx * (half - 0.03), sy * (half - 0.03), seat_z / 2),
                              rgba=_rgba(frame)))
    return [Box(0, 0, half, half)], geoms


def _person_geoms(rng) -> tuple[float, list[Geom]]:
    height = rng.uniform(1.55, 1.9)
    trousers, shirt, skin = _pick(rng, _CLOTHES), _pick(rng, _CLOTHES), _pick(rng, _SKIN)
    hip = 0.48 * height
    geoms = [Geom("capsule", (0.065, hip / 2 - 0.065), (0, s * 0.1, hip / 2), rgba=_rgba(trousers)) for s in (-1, 1)]
    torso = 0.3 * height
    geoms.append(Geom("capsule", (0.15, torso / 2 - 0.1), (0, 0, hip + torso / 2), rgba=_rgba(shirt)))
    geoms += [Geom("capsule", (0.045, torso / 2 - 0.05), (0, s * 0.19, hip + torso / 2), rgba=_rgba(shirt))
              for s in (-1, 1)]
    geoms.append(Geom("sphere", (0.11,), (0, 0, height - 0.11), rgba=_rgba(skin)))
    return 0.25, geoms


def _person(rng):
    radius, geoms = _person_geoms(rng)
    return [Circle(0, 0, radius)], geoms


def _cone(rng):
    scale = rng.uniform(0.85, 1.15)
    orange, white = (0.95, 0.40, 0.08), (0.95, 0.95, 0.95)
    geoms = [Geom("box", (0.18 * scale, 0.18 * scale, 0.015), (0, 0, 0.015), rgba=_rgba((0.1, 0.1, 0.1)))]
    z = 0.03
    for i, r in enumerate((0.15, 0.12, 0.09, 0.06, 0.035)):
        h = 0.12 * scale
        geoms.append(Geom("cylinder", (r * scale, h / 2), (0, 0, z + h / 2), rgba=_rgba(white if i == 2 else orange)))
        z += h
    return [Box(0, 0, 0.18 * scale, 0.18 * scale)], geoms


def _cart(rng):
    hx, hy = rng.uniform(0.35, 0.45), rng.uniform(0.2, 0.27)
    metal = _pick(rng, [(0.65, 0.67, 0.70), (0.30, 0.32, 0.36), (0.20, 0.30, 0.55)])
    geoms = [Geom("box", (hx, hy, 0.02), (0, 0, 0.85), rgba=_rgba(metal)),
             Geom("box", (hx, hy, 0.02), (0, 0, 0.25), rgba=_rgba(metal)),
             Geom("box", (hx * 0.6, hy * 0.7, 0.12), (0.05, 0, 0.99), rgba=_rgba((0.15, 0.15, 0.15)))]  # a device on top
    for sx in (-1, 1):
        for sy in (-1, 1):
            geoms.append(Geom("cylinder", (0.015, 0.43), (sx * (hx - 0.02), sy * (hy - 0.02), 0.43),
                              rgba=_rgba(metal)))
    return [Box(0, 0, hx, hy)], geoms


def _stool(rng):
    seat_z = rng.uniform(0.55, 0.7)
    colour = _pick(rng, [(0.10, 0.10, 0.10), (0.60, 0.10, 0.10), (0.15, 0.35, 0.55)])
    chrome = (0.75, 0.75, 0.78)
    geoms = [Geom("cylinder", (0.18, 0.03), (0, 0, seat_z), rgba=_rgba(colour)),
             Geom("cylinder", (0.025, seat_z / 2), (0, 0, seat_z / 2), rgba=_rgba(chrome))]
    for k in range(5):  # star base
        a = 2 * math.pi * k / 5
        geoms.append(Geom("box", (0.12, 0.018, 0.02), (0.12 * math.cos(a), 0.12 * math.sin(a), 0.04), yaw=a,
                          rgba=_rgba(chrome)))
    return [Circle(0, 0, 0.25)], geoms


def _drum(rng):
    r, h = rng.uniform(0.2, 0.27), rng.uniform(0.7, 0.9)
    colour = _pick(rng, [(0.10, 0.25, 0.65), (0.85, 0.70, 0.10), (0.15, 0.55, 0.35)])
    return [Circle(0, 0, r)], [Geom("ellipsoid", (r, r, h / 2), (0, 0, h / 2), rgba=_rgba(colour))]


def _ball(rng):
    r = rng.uniform(0.25, 0.33)
    colour = _pick(rng, [(0.80, 0.15, 0.50), (0.20, 0.60, 0.85), (0.60, 0.80, 0.20), (0.55, 0.30, 0.75)])
    return [Circle(0, 0, r)], [Geom("sphere", (r,), (0, 0, r), rgba=_rgba(colour))]


OBSTACLE_KINDS = {"box": _box, "bin": _bin, "chair": _chair, "person": _person,
                  "cone": _cone, "cart": _cart, "stool": _stool, "drum": _drum, "ball": _ball}


def _place(footprint, geoms, x, y, yaw):
    c, s = math.cos(yaw), math.sin(yaw)

    def tf(px, py):
        return x + c * px - s * py, y + s * px + c * py

    placed = []
    for shape in footprint:
        cx, cy = tf(shape.cx, shape.cy)
        placed.append(Box(cx, cy, shape.half_x, shape.half_y, shape.yaw + yaw) if isinstance(shape, Box)
                      else Circle(cx, cy, shape.radius))
    moved = [replace(g, pos=(*tf(g.pos[0], g.pos[1]), g.pos[2]), yaw=g.yaw + yaw) for g in geoms]
    return placed, moved


def _lateral_extent(footprint, corridor_dir: np.ndarray) -> float:
    """Half the obstacle's size across the corridor (footprint in its local frame, yaw relative)."""
    normal = np.array([-corridor_dir[1], corridor_dir[0]])
    extent = 0.0
    for shape in footprint:
        if isinstance(shape, Circle):
            extent = max(extent, shape.radius)
        else:
            c, s = math.cos(shape.yaw), math.sin(shape.yaw)
            axes = np.array([[c, s], [-s, c]])
            extent = max(extent, abs(axes[0] @ normal) * shape.half_x + abs(axes[1] @ normal) * shape.half_y)
    return extent


# --------------------------------------------------------------------------- layout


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
    return any(_segments_distance(line[i], line[i + 1], line[j], line[j + 1]) < clearance
               for i in range(n) for j in range(i + 2, n))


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
            boxes.append(Box(float(centre[0]), float(centre[1]), length / 2 + thickness / 2, thickness / 2,
                             math.atan2(d[1], d[0])))
    return boxes


def _end_wall(point: np.ndarray, direction: np.ndarray, outward: float, half_width: float) -> Box:
    centre = point + direction * outward * WALL_THICKNESS_M / 2
    return Box(float(centre[0]), float(centre[1]), WALL_THICKNESS_M / 2, half_width + WALL_THICKNESS_M,
               math.atan2(direction[1], direction[0]))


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
        paint = _pick(rng, [(0.88, 0.84, 0.74), (0.92, 0.92, 0.90), (0.72, 0.78, 0.82), (0.78, 0.84, 0.74),
                            (0.85, 0.76, 0.66), (0.70, 0.70, 0.72)])
        tile = _pick(rng, [(0.55, 0.55, 0.55), (0.45, 0.40, 0.35), (0.35, 0.38, 0.45), (0.62, 0.58, 0.50)])
        return Appearance("office", (_jitter(rng, paint), _jitter(rng, paint, 0.12)),
                          (_jitter(rng, tile), _jitter(rng, tile, 0.1)), (0.93, 0.93, 0.93),
                          ((0, 0, 0), (0, 0, 0)), light, light_dir, height)
    bench = _pick(rng, [(0.25, 0.40, 0.65), (0.85, 0.85, 0.82), (0.55, 0.60, 0.58), (0.70, 0.35, 0.20)])
    epoxy = _pick(rng, [(0.35, 0.50, 0.40), (0.50, 0.50, 0.48), (0.30, 0.35, 0.45)])
    tiles = _pick(rng, [(0.95, 0.95, 0.95), (0.80, 0.88, 0.92), (0.90, 0.88, 0.80)])
    return Appearance("lab", (_jitter(rng, bench), (0.95, 0.95, 0.95)), (_jitter(rng, epoxy), _jitter(rng, epoxy, 0.15)),
                      (0.80, 0.80, 0.82), (tiles, (0.45, 0.45, 0.48)), light, light_dir, height)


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
            if all(abs(s - t) >= params.obstacle_spacing_m for t in placed_s) and \
                    all(abs(s - c) >= width / 2 + 0.5 for c in corners):
                break
        else:
            continue
        point, d, _ = _along(line, s)
        normal = np.array([-d[1], d[0]])
        walker_ok = width >= 2 * 0.25 + params.min_gap_m + 0.35
        if params.walker_fraction > 0 and walker_ok and rng.random() < params.walker_fraction:
            radius, geoms = _person_geoms(rng)
            side = 1 if rng.random() < 0.5 else -1
            outer = side * (width / 2 - radius - 0.03)
            inner = side * (-width / 2 + params.min_gap_m + 0.1 + radius)
            a, b = point + normal * outer, point + normal * inner
            walkers.append(Walker(tuple(map(float, a)), tuple(map(float, b)), float(rng.uniform(*params.walker_speed_mps)),
                                  float(rng.random()), radius, math.atan2(normal[1], normal[0]), geoms))
            placed_s.append(s)
            continue
        if not params.obstacle_kinds:
            continue
        kind = _pick(rng, params.obstacle_kinds)
        footprint, geoms = OBSTACLE_KINDS[kind](rng)
        rel_yaw = float(rng.uniform(-0.35, 0.35)) if isinstance(footprint[0], Box) else float(rng.uniform(-math.pi, math.pi))
        yaw = math.atan2(d[1], d[0]) + rel_yaw
        extent = _lateral_extent([replace(f, yaw=rel_yaw) if isinstance(f, Box) else f for f in footprint],
                                 np.array([1.0, 0.0]))
        half, gap = width / 2, params.min_gap_m
        left_hi, right_lo = half - extent - gap, -half + extent + gap  # gap left of it / right of it
        ranges = [(r0, r1) for r0, r1 in ((-half + extent, left_hi), (right_lo, half - extent)) if r1 >= r0]
        if not ranges:
            continue
        spans = np.array([r1 - r0 for r0, r1 in ranges]) + 1e-6
        r0, r1 = ranges[int(rng.choice(len(ranges), p=spans / spans.sum()))]
        u = float(rng.uniform(r0, r1))
        centre = point + normal * u
        fp, gs = _place(footprint, geoms, float(centre[0]), float(centre[1]), yaw)
        obstacles.append(Obstacle(kind, fp, gs))
        placed_s.append(s)

    return World(family, seed, params, line, width, walls, backdrop, obstacles, walkers, start, goal,
                 _appearance(rng, family, params))


MAX_ATTEMPTS = 60


def generate_world(family: str, seed: int, params: WorldParams | None = None,
                   robot_radius_m: float = ROBOT_RADIUS_M) -> World:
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
    raise UserError(f"no passable {family} world found for seed {seed} in {MAX_ATTEMPTS} draws; "
                    "the world parameters leave too little room (widen width_m or lower obstacle_density_per_m)")
