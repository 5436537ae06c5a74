"""The route planner: clearance map, passability check and cost-to-go field of one world.

The corridor is rasterized on a grid (4 cm by default). Each cell holds its clearance: the
distance from the cell centre to the nearest wall, obstacle or walker sweep. A robot disc of
radius r can stand on a cell whose clearance is at least r plus a small margin.

- `passable`: the start and the goal line lie in one connected region of such cells. Worlds
  that fail this are redrawn by `generate_world`.
- `cost_to_go`: Dijkstra from the goal line over every collision-free cell, with each step's
  cost raised where less than `PREFERRED_CLEARANCE_M` is free beside the disc, so that the
  route keeps to the middle of the free space (mid-corridor, midway between an obstacle and the
  wall), as a careful teleoperator drives and as the camera can see. It is defined on every
  cell the robot can occupy without touching anything, so a robot pushed off the route (noise
  injection) always has a way back. With `obstacle_shadow_m` > 0 each standing obstacle also casts
  a shadow that far downstream along the corridor, which raises the cost as the obstacle does but
  blocks nothing: the route keeps its line past an obstacle and swings back to the middle only once
  the obstacle lies that far behind (a teleoperator who remembers what is beside the robot).
  With `obstacle_berth_m` > 0 the cost sees every standing obstacle's footprint that much larger
  (walls and walkers as they are), so the route gives obstacles a wider berth where the corridor
  has room, passing nearer the wall on the other side; what is passable does not change.
  With `person_berth_m` > 0 the cost sees standing people's footprints that much larger: a person
  may step aside at any moment, and one frame does not tell a standing person from a walking one.
  With `approach_m` > 0 each standing obstacle and each walker's strip also casts a shadow that far
  upstream: the route reaches the line it passes them on that far before them, while they are still
  in the camera's view (one frame cannot show why a robot swerves past what it no longer sees).
  `walker_approach_m` casts the walkers' shadows at least that far (the longer of the two).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from fusionnav.sim.geometry import Box, Capsule, ShapeSet

RESOLUTION_M = 0.04
PASS_MARGIN_M = 0.03  # a passage must leave this much free on each side of the disc
PREFERRED_CLEARANCE_M = 0.8  # free space beside the disc below which steps cost more: routes keep to the middle
CLEARANCE_WEIGHT = 6.0
TIGHT_PENALTY = 30.0  # extra cost factor on cells with less than PASS_MARGIN_M to spare

_STEPS = [(1, 0), (0, 1), (1, 1), (1, -1)]  # half of the 8-neighbourhood; edges are undirected
_CHORD_SAMPLES = np.linspace(0.2, 1.0, 9)  # where a straight line to a lookahead point is checked


@dataclass
class Plan:
    """Grid maps of one world for one robot radius; cell (iy, ix) has centre origin + (ix, iy) * resolution."""

    origin: tuple[float, float]
    resolution_m: float
    shape: tuple[int, int]  # (ny, nx)
    robot_radius_m: float
    clearance: np.ndarray  # (ny, nx) m; -inf outside the corridor
    cost_to_go: np.ndarray  # (ny * nx,) weighted metres to the goal line; inf where unreachable
    next_cell: np.ndarray  # (ny * nx,) flat index of the next cell toward the goal; < 0 at the goal
    passable: bool
    route: np.ndarray  # (P, 2) centre line the demonstrator would drive from the start, to the goal
    route_length_m: float

    def cell_index(self, x_m: float, y_m: float) -> int:
        """Flat index of the cell under a point, or -1 off the grid."""
        ix = int(round((x_m - self.origin[0]) / self.resolution_m))
        iy = int(round((y_m - self.origin[1]) / self.resolution_m))
        if 0 <= ix < self.shape[1] and 0 <= iy < self.shape[0]:
            return iy * self.shape[1] + ix
        return -1

    def cell_centre(self, index: int) -> tuple[float, float]:
        iy, ix = divmod(int(index), self.shape[1])
        return self.origin[0] + ix * self.resolution_m, self.origin[1] + iy * self.resolution_m

    def lookahead(self, x_m: float, y_m: float, distance_m: float) -> tuple[float, float] | None:
        """The point up to `distance_m` further along the best route from here that the robot can drive
        straight at without losing clearance (so pure pursuit never cuts a corner into an obstacle);
        None where no route starts."""
        index = self.cell_index(x_m, y_m)
        if index < 0 or not math.isfinite(self.cost_to_go[index]):
            return None
        travelled, chain = 0.0, [index]
        while travelled < distance_m:
            following = int(self.next_cell[chain[-1]])
            if following < 0:
                break
            travelled += self.resolution_m * (
                1.4142135623730951 if _is_diagonal(chain[-1], following, self.shape[1]) else 1.0
            )
            chain.append(following)
        needed = min(self.robot_radius_m + PASS_MARGIN_M, float(self.clearance.flat[index]) - 0.01)
        for candidate in reversed(chain[1:]):
            target = self.cell_centre(candidate)
            if self._chord_is_clear(x_m, y_m, target, needed):
                return target
        return self.cell_centre(chain[min(1, len(chain) - 1)])

    def _chord_is_clear(self, x_m: float, y_m: float, target: tuple[float, float], needed_m: float) -> bool:
        t = _CHORD_SAMPLES
        ix = np.rint((x_m + t * (target[0] - x_m) - self.origin[0]) / self.resolution_m).astype(np.int64)
        iy = np.rint((y_m + t * (target[1] - y_m) - self.origin[1]) / self.resolution_m).astype(np.int64)
        return bool((self.clearance[iy, ix] >= needed_m).all())

    def clearance_at(self, x_m: float, y_m: float) -> float:
        index = self.cell_index(x_m, y_m)
        return float(self.clearance.flat[index]) if index >= 0 else -math.inf


def _is_diagonal(a: int, b: int, nx: int) -> bool:
    return abs(a - b) not in (1, nx)


def _distance_to_segments(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """(N, segments) distances from points to each segment of the polyline."""
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(((points[:, None, :] - a) * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
    nearest = a + t[..., None] * ab
    return np.linalg.norm(points[:, None, :] - nearest, axis=-1)


def _distance_to_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    return _distance_to_segments(points, line).min(axis=1)


def _corridor_direction(line: np.ndarray, point: np.ndarray) -> np.ndarray:
    segment = int(np.argmin(_distance_to_segments(point[None], line)[0]))
    return (line[segment + 1] - line[segment]) / np.linalg.norm(line[segment + 1] - line[segment])


def _walker_approaches(world, length_m: float, step_m: float = 0.1) -> list[Capsule]:
    """Each walker's strip swept `length_m` upstream along the corridor, as copies `step_m` apart."""
    approaches = []
    for w in world.walkers:
        a, b = np.array(w.a), np.array(w.b)
        back = -_corridor_direction(world.centerline, (a + b) / 2)
        for k in range(1, int(round(length_m / step_m)) + 1):
            p, q = a + k * step_m * back, b + k * step_m * back
            approaches.append(Capsule(float(p[0]), float(p[1]), float(q[0]), float(q[1]), w.radius_m))
    return approaches


def _shadows(world, length_m: float) -> list[Capsule]:
    """Each obstacle footprint's shadow: a capsule of its circumradius from its centre `length_m`
    along the corridor's direction there (upstream where `length_m` < 0)."""
    line = world.centerline
    shadows = []
    for shape in (s for o in world.obstacles for s in o.footprint):
        centre = np.array([shape.cx, shape.cy])
        end = centre + length_m * _corridor_direction(line, centre)
        radius = math.hypot(shape.half_x, shape.half_y) if isinstance(shape, Box) else shape.radius
        shadows.append(Capsule(float(centre[0]), float(centre[1]), float(end[0]), float(end[1]), radius))
    return shadows


def plan_world(
    world,
    robot_radius_m: float,
    resolution_m: float = RESOLUTION_M,
    obstacle_shadow_m: float = 0.0,
    obstacle_berth_m: float = 0.0,
    person_berth_m: float = 0.0,
    approach_m: float = 0.0,
    walker_approach_m: float = 0.0,
) -> Plan:
    """Rasterize `world`, check that it is passable and compute the cost-to-go field (see the module's
    docstring for the route settings `obstacle_shadow_m` to `walker_approach_m`)."""
    xmin, ymin, xmax, ymax = world.bounds(margin_m=0.0)
    nx = int(math.ceil((xmax - xmin) / resolution_m)) + 1
    ny = int(math.ceil((ymax - ymin) / resolution_m)) + 1
    gx, gy = np.meshgrid(xmin + np.arange(nx) * resolution_m, ymin + np.arange(ny) * resolution_m)
    points = np.stack([gx.ravel(), gy.ravel()], axis=1)
    inside = _distance_to_polyline(points, world.centerline) <= world.width_m / 2
    clearance = np.full(nx * ny, -np.inf)
    clearance[inside] = world.planning_shapes.distance(points[inside])

    free = clearance - robot_radius_m  # space to spare beside the disc, m
    occupiable = free > 0.0
    roomy = free >= PASS_MARGIN_M
    felt = free  # what the route's cost sees: the free space, less the obstacles' shadows
    if obstacle_shadow_m > 0 and world.obstacles:
        felt = free.copy()
        felt[inside] = np.minimum(
            free[inside], ShapeSet(_shadows(world, obstacle_shadow_m)).distance(points[inside]) - robot_radius_m
        )
    if obstacle_berth_m > 0 and world.obstacles:
        felt = felt.copy()
        footprints = ShapeSet([s for o in world.obstacles for s in o.footprint])
        felt[inside] = np.minimum(felt[inside], footprints.distance(points[inside]) - robot_radius_m - obstacle_berth_m)
    people = [s for o in world.obstacles if o.kind == "person" for s in o.footprint]
    if person_berth_m > 0 and people:
        felt = felt.copy()
        felt[inside] = np.minimum(
            felt[inside], ShapeSet(people).distance(points[inside]) - robot_radius_m - obstacle_berth_m - person_berth_m
        )
    walker_approach_m = max(approach_m, walker_approach_m)
    if (approach_m > 0 and world.obstacles) or (walker_approach_m > 0 and world.walkers):
        felt = felt.copy()
        ahead = (_shadows(world, -approach_m) if approach_m > 0 else []) + _walker_approaches(world, walker_approach_m)
        felt[inside] = np.minimum(felt[inside], ShapeSet(ahead).distance(points[inside]) - robot_radius_m)
    shortfall = np.clip((PREFERRED_CLEARANCE_M - felt) / PREFERRED_CLEARANCE_M, 0, 1)
    step_cost = 1.0 + CLEARANCE_WEIGHT * shortfall**2 + np.where(roomy, 0.0, TIGHT_PENALTY)

    goal_mid = (np.array(world.goal[0]) + np.array(world.goal[1])) / 2
    along = (points - goal_mid) @ np.array(world.goal_direction)
    across = (points - goal_mid) @ np.array([-world.goal_direction[1], world.goal_direction[0]])
    beyond_goal = (along >= 0) & (along <= world.goal_offset_m) & (np.abs(across) <= world.width_m / 2)
    goal_cells = np.flatnonzero(beyond_goal & occupiable)

    rows, cols, weights = [], [], []
    flat = np.arange(nx * ny).reshape(ny, nx)
    for dx, dy in _STEPS:
        src = flat[max(0, -dy) : ny - max(0, dy), 0 : nx - dx].ravel()
        dst = src + dy * nx + dx
        keep = occupiable[src] & occupiable[dst]
        src, dst = src[keep], dst[keep]
        rows.append(src)
        cols.append(dst)
        weights.append(resolution_m * math.hypot(dx, dy) * (step_cost[src] + step_cost[dst]) / 2)
    graph = coo_matrix(
        (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(nx * ny, nx * ny)
    ).tocsr()
    if len(goal_cells):
        cost_to_go, predecessors = dijkstra(
            graph, directed=False, indices=goal_cells, min_only=True, return_predecessors=True
        )[:2]
    else:
        cost_to_go, predecessors = np.full(nx * ny, np.inf), np.full(nx * ny, -9999)

    labels, _ = ndimage.label(roomy.reshape(ny, nx), structure=np.ones((3, 3)))
    labels = labels.ravel()
    plan = Plan(
        (float(xmin), float(ymin)),
        resolution_m,
        (ny, nx),
        robot_radius_m,
        clearance.reshape(ny, nx).astype(np.float32),
        cost_to_go,
        predecessors.astype(np.int64),
        False,
        np.zeros((0, 2)),
        math.inf,
    )
    start = plan.cell_index(world.start.x_m, world.start.y_m)
    plan.passable = bool(start >= 0 and labels[start] > 0 and np.isin(labels[start], labels[goal_cells]))
    if start >= 0 and math.isfinite(cost_to_go[start]):
        chain = [start]
        while predecessors[chain[-1]] >= 0:
            chain.append(int(predecessors[chain[-1]]))
        plan.route = points[chain]
        plan.route_length_m = float(np.sum(np.linalg.norm(np.diff(plan.route, axis=0), axis=1)))
    return plan
