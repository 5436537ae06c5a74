"""Why a closed-loop trial failed, decided from the world's geometry where it ended.

`classify_failure` gives one class per failed trial (None for a success), checked in this order:

- `nonfinite_command`: the policy output NaN or ±inf at least once (the watchdog stopped the
  base for each such step, as on the robot); a broken output explains whatever came after it, so
  it is checked first.
- A collision is put down to whatever is nearest the robot's centre at the pose and moment of
  the collision, by the signed distances the collision check itself uses
  (`fusionnav.sim.geometry`):
  `walker` (a person walking across, where they were at that moment), `obstacle` (a standing
  object's footprint, standing people included), or a wall: `wall_corner` when the robot's
  centre was within one corridor width of a turn of the corridor (an inner vertex of its
  centreline: a 90° corner in the known family, a 25–50° bend in the unknown), `wall_straight`
  anywhere else (the end walls included).
- A timeout is `stuck` when the robot got nowhere in the last `STUCK_WINDOW_S` seconds: its
  furthest progress along the corridor grew by less than `STUCK_PROGRESS_M` (it circled, turned
  to and fro, or drove back); otherwise `timeout` (still getting further, too slowly).

Progress along the corridor is the arc length of the nearest point on the corridor's centreline.

`touched_obstacle_kind` names the kind of standing obstacle an `obstacle` collision touched (a
cone, a stool, ...), the one whose footprint is nearest the robot's centre.

`closest_approach_m` says how close a trial came to each kind of thing, failed or not: the
clearance the policy keeps from walls, walkers and each obstacle kind, beside which the
demonstrator's own in the same worlds is the yardstick (`reproduce` drives the one that labelled
its data; `fusionnav navigate --demonstrator` drives the default one). It is measured at the
control steps' poses, 2 cm apart at 0.1 m/s and 5 Hz.

`contact_bearing_deg` says where on the robot a collision touched: the bearing of the touched
surface from the heading (left positive). A contact further round than the camera's half field of
view (about 34° on the simulated D415) is *side-on*: the robot turned or drifted into something
beside it, which its one frame could no longer show, rather than driving head-on into what it saw.
"""

from __future__ import annotations

import math

import numpy as np

from fusionnav.errors import UserError
from fusionnav.sim.geometry import ShapeSet
from fusionnav.sim.robot import COLLISION, GOAL, TIMEOUT, RobotParams
from fusionnav.sim.world_params import GOAL_OFFSET_M

FAILURE_CLASSES = ("wall_straight", "wall_corner", "obstacle", "walker", "timeout", "stuck", "nonfinite_command")
STUCK_WINDOW_S = 30.0
STUCK_PROGRESS_M = 0.5  # in STUCK_WINDOW_S at 0.1 m/s the robot drives 3 m
PASSED_WITHIN_M = 1.0  # closest_approach_m: what the robot's edge came this close to, it passed (lanes are 1–2 m wide)


def check_failure_class(failure: str) -> str:
    if failure not in FAILURE_CLASSES:
        raise UserError(f"unknown failure class {failure!r}; choose from {', '.join(FAILURE_CLASSES)}")
    return failure


def classify_failure(
    world, outcome: str, path_xy: np.ndarray, time_s: float, nonfinite_commands: int, robot: RobotParams | None = None
) -> str | None:
    """The failure class of a trial in `world` (see the module docstring); None when it reached the goal.

    `path_xy` (N, 2) holds the robot's centre once per control step and its last row is where the
    trial ended; `time_s` is when it ended (walkers move, so a collision needs the moment).
    """
    if outcome == GOAL:
        return None
    if nonfinite_commands > 0:
        return "nonfinite_command"
    path_xy = np.asarray(path_xy, dtype=np.float64).reshape(-1, 2)
    if outcome == COLLISION:
        x, y = path_xy[-1]
        touched = _nearest_thing(world, x, y, time_s)
        if touched != "wall":
            return touched
        turns = world.centerline[1:-1]
        near_turn = len(turns) > 0 and np.hypot(turns[:, 0] - x, turns[:, 1] - y).min() <= world.width_m
        return "wall_corner" if near_turn else "wall_straight"
    if outcome != TIMEOUT:
        raise ValueError(f"trial outcome {outcome!r} is not goal, collision or timeout")
    furthest = np.maximum.accumulate(distance_along_corridor(world, path_xy))
    window_steps = int(round(STUCK_WINDOW_S * (robot or RobotParams()).control_hz))
    before = furthest[max(0, len(furthest) - 1 - window_steps)]
    return "stuck" if furthest[-1] - before < STUCK_PROGRESS_M else "timeout"


def contact_bearing_deg(world, x_m: float, y_m: float, heading_rad: float, time_s: float, failure: str | None):
    """For a collision (`failure` a wall, obstacle or walker class): the bearing in degrees, in
    (-180, 180], left positive, from the robot's heading to the nearest point of what it touched;
    None for any other trial."""
    if failure not in ("wall_straight", "wall_corner", "obstacle", "walker"):
        return None
    if failure == "walker":
        px, py = min(
            (pos for pos in world.walker_positions(time_s)), key=lambda pos: math.hypot(pos[0] - x_m, pos[1] - y_m)
        )
        direction = math.atan2(py - y_m, px - x_m)
    else:
        shapes = _surfaces(world, "wall" if failure.startswith("wall") else "obstacle")
        step = 1e-3  # the signed distance falls toward the surface: its gradient points away from it
        gx = shapes.distance_at(x_m + step, y_m) - shapes.distance_at(x_m - step, y_m)
        gy = shapes.distance_at(x_m, y_m + step) - shapes.distance_at(x_m, y_m - step)
        direction = math.atan2(-gy, -gx)
    return round(math.degrees(math.remainder(direction - heading_rad, 2 * math.pi)), 1)


def touched_obstacle_kind(world, x_m: float, y_m: float, failure: str | None) -> str | None:
    """For an `obstacle` collision: the kind of the standing obstacle whose footprint is nearest
    (x_m, y_m) (`fusionnav.sim.obstacles`); None for any other trial."""
    if failure != "obstacle" or not world.obstacles:
        return None
    return min(world.obstacles, key=lambda o: ShapeSet(o.footprint).distance_at(x_m, y_m)).kind


def closest_approach_m(world, path_xy: np.ndarray, times_s: np.ndarray, robot_radius_m: float) -> dict[str, float]:
    """How close the robot's edge came over a trial to each kind of thing it passed, in metres (0
    where it touched): `wall`, each standing obstacle kind (`cone`, `stool`, `box`, ...) and `walker`
    (where each person was at that moment). A thing is passed when the edge came within
    `PASSED_WITHIN_M` of it (a trial that ended before it reached a stool says nothing of stools).
    `path_xy` (N, 2) and `times_s` (N,) are the trial's poses."""
    points = np.asarray(path_xy, dtype=np.float64).reshape(-1, 2)
    centre_gap = {"wall": float(_surfaces(world, "wall").distance(points).min())}
    for obstacle in world.obstacles:
        gap = float(ShapeSet(obstacle.footprint).distance(points).min())
        centre_gap[obstacle.kind] = min(centre_gap.get(obstacle.kind, math.inf), gap)
    if world.walkers:
        where = np.array([world.walker_positions(t) for t in times_s])  # (N, walkers, 2)
        radii = np.array([w.radius_m for w in world.walkers])
        centre_gap["walker"] = float((np.linalg.norm(where - points[:, None, :], axis=-1) - radii).min())
    edge_gap = {kind: max(0.0, gap - robot_radius_m) for kind, gap in centre_gap.items()}
    return {kind: round(gap, 3) for kind, gap in edge_gap.items() if gap <= PASSED_WITHIN_M}


def failure_details(side_on: int, obstacle_kinds: dict[str, int] | None = None) -> str:
    """' (2 side-on; cone 2, stool 1)' for a failure class's count: its side-on collisions and, for
    obstacles, the kinds touched; '' when there is neither."""
    parts = [f"{side_on} side-on"] if side_on else []
    if obstacle_kinds:
        parts.append(", ".join(f"{kind} {n}" for kind, n in obstacle_kinds.items()))
    return f" ({'; '.join(parts)})" if parts else ""


def is_side_on(bearing_deg: float | None, camera_half_fov_deg: float) -> bool:
    """A collision touched the robot outside the camera's horizontal field of view."""
    return bearing_deg is not None and abs(bearing_deg) > camera_half_fov_deg


def corridor_progress(world, path_xy: np.ndarray) -> float:
    """How far the robot got at best, as a fraction (0–1) of the corridor from its start to the goal line."""
    start, goal = distance_along_corridor(world, np.array([world.start[:2]]))[0], world.length_m - GOAL_OFFSET_M
    furthest = float(distance_along_corridor(world, path_xy).max())
    return float(np.clip((furthest - start) / (goal - start), 0.0, 1.0))


def distance_along_corridor(world, points: np.ndarray) -> np.ndarray:
    """(N,) metres along the corridor's centreline, from its start wall, of the nearest centreline
    point to each of (N, 2) points."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    a, b = world.centerline[:-1], world.centerline[1:]
    ab = b - a
    length = np.linalg.norm(ab, axis=1)
    t = np.clip(((points[:, None, :] - a) * ab).sum(-1) / (length**2), 0.0, 1.0)  # (N, segments)
    nearest = a + t[..., None] * ab
    segment = np.linalg.norm(points[:, None, :] - nearest, axis=-1).argmin(axis=1)
    start_of = np.concatenate([[0.0], np.cumsum(length)[:-1]])
    return start_of[segment] + t[np.arange(len(points)), segment] * length[segment]


def _surfaces(world, kind: str) -> ShapeSet:
    """The world's walls, or its standing obstacles' footprints, as one shape set."""
    return ShapeSet(world.walls if kind == "wall" else [s for o in world.obstacles for s in o.footprint])


def _nearest_thing(world, x: float, y: float, time_s: float) -> str:
    """ "walker", "obstacle" or "wall": whichever surface is nearest (or deepest in) at this point and moment."""
    distances = {
        "wall": _surfaces(world, "wall").distance_at(x, y),
        "obstacle": _surfaces(world, "obstacle").distance_at(x, y),
        "walker": min(
            (
                math.hypot(x - px, y - py) - w.radius_m
                for w, (px, py) in zip(world.walkers, world.walker_positions(time_s))
            ),
            default=math.inf,
        ),
    }
    return min(distances, key=distances.get)
