"""Planar footprints (boxes, circles, capsules) and signed distances to them, in metres.

Every collision question in the simulator is "how far is the robot's centre from the nearest
footprint?": the robot disc of radius r touches a footprint when that distance is below r. The
same functions build the planner's clearance map, so the demonstrator and the collision check
can never disagree about where an obstacle is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Box:
    """A rectangle: centre (m), half extents along its own axes (m), yaw (rad)."""

    cx: float
    cy: float
    half_x: float
    half_y: float
    yaw: float = 0.0


@dataclass(frozen=True)
class Circle:
    cx: float
    cy: float
    radius: float


@dataclass(frozen=True)
class Capsule:
    """All points within `radius` of the segment a–b (a person walking to and fro sweeps one)."""

    ax: float
    ay: float
    bx: float
    by: float
    radius: float


class ShapeSet:
    """A fixed set of footprints with vectorized signed distance (negative inside a shape)."""

    def __init__(self, shapes: list[Box | Circle | Capsule]):
        self.shapes = list(shapes)
        boxes = [s for s in shapes if isinstance(s, Box)]
        self._box_centre = np.array([[b.cx, b.cy] for b in boxes], dtype=np.float64).reshape(-1, 2)
        self._box_half = np.array([[b.half_x, b.half_y] for b in boxes], dtype=np.float64).reshape(-1, 2)
        yaw = np.array([b.yaw for b in boxes], dtype=np.float64)
        self._box_cos, self._box_sin = np.cos(yaw), np.sin(yaw)
        circles = [s for s in shapes if isinstance(s, Circle)]
        self._circle = np.array([[c.cx, c.cy, c.radius] for c in circles], dtype=np.float64).reshape(-1, 3)
        capsules = [s for s in shapes if isinstance(s, Capsule)]
        self._capsule = np.array([[c.ax, c.ay, c.bx, c.by, c.radius] for c in capsules], dtype=np.float64).reshape(
            -1, 5
        )

    def __len__(self) -> int:
        return len(self.shapes)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (m) from each of (N, 2) points to the nearest shape; +inf with no shapes."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        best = np.full(len(points), np.inf)
        px, py = points[:, 0:1], points[:, 1:2]  # (N, 1), broadcast against shapes
        if len(self._box_centre):
            dx, dy = px - self._box_centre[:, 0], py - self._box_centre[:, 1]
            local_x = np.abs(dx * self._box_cos + dy * self._box_sin) - self._box_half[:, 0]
            local_y = np.abs(-dx * self._box_sin + dy * self._box_cos) - self._box_half[:, 1]
            outside = np.hypot(np.maximum(local_x, 0), np.maximum(local_y, 0))
            inside = np.minimum(np.maximum(local_x, local_y), 0)
            best = np.minimum(best, (outside + inside).min(axis=1))
        if len(self._circle):
            c = self._circle
            best = np.minimum(best, (np.hypot(px - c[:, 0], py - c[:, 1]) - c[:, 2]).min(axis=1))
        if len(self._capsule):
            c = self._capsule
            seg_x, seg_y = c[:, 2] - c[:, 0], c[:, 3] - c[:, 1]
            seg_len2 = np.maximum(seg_x**2 + seg_y**2, 1e-12)
            t = np.clip(((px - c[:, 0]) * seg_x + (py - c[:, 1]) * seg_y) / seg_len2, 0.0, 1.0)
            near_x, near_y = c[:, 0] + t * seg_x, c[:, 1] + t * seg_y
            best = np.minimum(best, (np.hypot(px - near_x, py - near_y) - c[:, 4]).min(axis=1))
        return best

    def distance_at(self, x: float, y: float) -> float:
        """Signed distance (m) from one point to the nearest shape."""
        return float(self.distance(np.array([[x, y]]))[0])


def segments_cross(
    p0: tuple[float, float], p1: tuple[float, float], a: tuple[float, float], b: tuple[float, float]
) -> bool:
    """Whether the segment p0–p1 (a step of the robot) crosses or touches the segment a–b (a line)."""

    def orient(o, p, q) -> float:
        return (p[0] - o[0]) * (q[1] - o[1]) - (p[1] - o[1]) * (q[0] - o[0])

    d1, d2 = orient(a, b, p0), orient(a, b, p1)
    d3, d4 = orient(p0, p1, a), orient(p0, p1, b)
    return (d1 * d2 <= 0) and (d3 * d4 <= 0) and not (d1 == d2 == 0)
