"""World parameters: every range a world is drawn from, the two families' defaults, and overrides.

`world_params(family, overrides)` gives a family's defaults with some of them changed (as the
`--world-param KEY=VALUE` flags give them, parsed by `parse_overrides`), and refuses impossible ones;
and the fixed sizes every world shares (wall thickness, where the start and the goal line lie).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from fusionnav.errors import UserError
from fusionnav.sim.obstacles import OBSTACLE_KINDS
from fusionnav.sim.robot import RobotParams

FAMILIES = ("known", "unknown")
WALL_THICKNESS_M = 0.1
START_OFFSET_M = 0.5  # the robot starts this far along the centreline from the wall behind it
GOAL_OFFSET_M = 0.6  # the goal line lies this far before the wall at the corridor's end
ROBOT_RADIUS_M = RobotParams.radius_m  # the default robot disc; the passability check takes the real one
LAB_BENCH_DEPTH_M = 0.6  # lab lanes: from the bench fronts to the tiled wall behind them
MAX_LENGTH_M = 200.0  # longer corridors take minutes to build and hours to drive at 0.1 m/s
MAX_WIDTH_M = 10.0
MAX_TURNS = 12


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
        for item in fields(self):
            value = getattr(self, item.name)
            if item.name != "obstacle_kinds" and not all(math.isfinite(v) for v in np.atleast_1d(value)):
                raise UserError(f"world parameter {item.name} must be finite, got {value}")
        for name in (
            "length_m",
            "width_m",
            "turns",
            "turn_angle_deg",
            "walker_speed_mps",
            "wall_height_m",
            "light_intensity",
        ):
            low, high = getattr(self, name)
            if not (math.isfinite(low) and math.isfinite(high)) or low > high or low < 0:
                raise UserError(
                    f"world parameter {name} must be a range low,high with 0 <= low <= high, got {low},{high}"
                )
        limits = {"length_m": MAX_LENGTH_M, "width_m": MAX_WIDTH_M, "turns": MAX_TURNS}
        for name, most in limits.items():
            if getattr(self, name)[1] > most:
                raise UserError(f"world parameter {name} must be at most {most:g}, got {getattr(self, name)[1]:g}")
        if self.start_clear_m < 0 or self.goal_clear_m < 0:
            raise UserError(
                f"start_clear_m and goal_clear_m must be >= 0, got {self.start_clear_m:g} and {self.goal_clear_m:g}"
            )
        if self.start_clear_m + self.goal_clear_m >= self.length_m[0]:
            raise UserError(
                f"start_clear_m {self.start_clear_m:g} + goal_clear_m {self.goal_clear_m:g} leave no room in "
                f"corridors of length_m {self.length_m[0]:g}"
            )
        least_gap = 2 * robot_radius_m + 0.06
        if self.min_gap_m < least_gap:
            raise UserError(
                f"min_gap_m {self.min_gap_m:g} is too narrow for the robot disc "
                f"(diameter {2 * robot_radius_m:g} m); use at least {least_gap:g}"
            )
        if self.width_m[0] < self.min_gap_m:
            raise UserError(
                f"width_m {self.width_m[0]:g} is narrower than min_gap_m {self.min_gap_m:g}: "
                "the robot could not pass; widen the corridor"
            )
        if self.min_segment_m < self.width_m[1] + 1.0 - 1e-9:
            raise UserError(
                f"min_segment_m {self.min_segment_m:g} is too short for corridors up to "
                f"{self.width_m[1]:g} m wide; use at least width + 1 = {self.width_m[1] + 1.0:g}"
            )
        needed = (self.turns[0] + 1) * self.min_segment_m
        if self.length_m[0] < needed:
            raise UserError(
                f"length_m {self.length_m[0]:g} cannot hold {self.turns[0]} turns with segments of "
                f"min_segment_m {self.min_segment_m:g}; use length_m >= {needed:g} or fewer turns"
            )
        shortest = START_OFFSET_M + GOAL_OFFSET_M + 1.0
        if self.length_m[0] < shortest:
            raise UserError(f"length_m {self.length_m[0]:g} is too short; use at least {shortest:g}")
        if self.turn_angle_deg[1] > 90:
            raise UserError(
                f"turn_angle_deg {self.turn_angle_deg[1]:g} is sharper than 90°, which corridors here do not have"
            )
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
            raise UserError(
                f"start_lateral_jitter_m {self.start_lateral_jitter_m:g} would start the robot "
                "against a wall; use less than half the spare width"
            )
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
        raise UserError(
            f"world parameter {key} takes {'a range low,high' if isinstance(current, tuple) else 'a number'}, "
            f"got {raw!r}"
        ) from None


FAMILY_DEFAULTS = {
    "known": WorldParams(
        length_m=(8.0, 12.0),
        width_m=(1.4, 2.2),
        turns=(0, 2),
        turn_angle_deg=(90.0, 90.0),
        min_segment_m=3.2,
        obstacle_density_per_m=0.45,
        obstacle_spacing_m=1.8,
        obstacle_kinds=("box", "bin", "chair", "person"),
        walker_fraction=0.2,
        walker_speed_mps=(0.2, 0.4),
        min_gap_m=0.6,
        start_clear_m=1.5,
        goal_clear_m=0.6,
        wall_height_m=(2.2, 2.8),
        light_intensity=(0.45, 1.0),
        start_heading_jitter_deg=8.0,
        start_lateral_jitter_m=0.1,
    ),
    "unknown": WorldParams(
        length_m=(7.0, 10.0),
        width_m=(1.1, 1.4),
        turns=(1, 2),
        turn_angle_deg=(25.0, 50.0),
        min_segment_m=2.4,
        obstacle_density_per_m=0.5,
        obstacle_spacing_m=1.8,
        obstacle_kinds=("cone", "cart", "stool", "drum", "ball"),
        walker_fraction=0.0,
        walker_speed_mps=(0.2, 0.4),
        min_gap_m=0.6,
        start_clear_m=1.5,
        goal_clear_m=0.6,
        wall_height_m=(0.85, 0.95),
        light_intensity=(0.35, 0.9),
        start_heading_jitter_deg=8.0,
        start_lateral_jitter_m=0.08,
    ),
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
