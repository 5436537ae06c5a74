"""The obstacle catalogue: each kind's footprint (for collisions) and geoms (for the renderer).

Known family: cardboard boxes, bins, chairs, people. Unknown family: traffic cones, carts, stools,
drums, exercise balls. `OBSTACLE_KINDS` maps each kind's name to its maker, `maker(rng)`; an
`Obstacle` is a footprint and the `Geom`s (visual primitives) the renderer draws.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from fusionnav.sim.geometry import Box, Circle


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


_CARDBOARD = [(0.62, 0.46, 0.30), (0.70, 0.55, 0.38), (0.55, 0.40, 0.26)]
_CLOTHES = [
    (0.15, 0.20, 0.45),
    (0.55, 0.10, 0.12),
    (0.20, 0.35, 0.20),
    (0.30, 0.30, 0.32),
    (0.75, 0.65, 0.45),
    (0.10, 0.10, 0.12),
    (0.85, 0.85, 0.85),
]
_SKIN = [(0.93, 0.78, 0.64), (0.78, 0.57, 0.42), (0.45, 0.30, 0.20)]


def rgba(rgb, alpha=1.0):
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]), alpha)


def pick(rng, options):
    return options[int(rng.integers(len(options)))]


def jitter(rng, rgb, amount=0.06):
    return tuple(float(np.clip(c + rng.uniform(-amount, amount), 0, 1)) for c in rgb)


def _box(rng):
    hx, hy, h = rng.uniform(0.15, 0.33), rng.uniform(0.15, 0.33), rng.uniform(0.35, 0.7)
    colour = jitter(rng, pick(rng, _CARDBOARD))
    geoms = [Geom("box", (hx, hy, h / 2), (0, 0, h / 2), rgba=rgba(colour))]
    if rng.random() < 0.35:  # a smaller box on top
        top = rng.uniform(0.2, 0.35)
        geoms.append(
            Geom(
                "box",
                (hx * 0.6, hy * 0.6, top / 2),
                (0, 0, h + top / 2),
                yaw=rng.uniform(-0.2, 0.2),
                rgba=rgba(jitter(rng, colour)),
            )
        )
    return [Box(0, 0, hx, hy)], geoms


def _bin(rng):
    r, h = rng.uniform(0.15, 0.22), rng.uniform(0.5, 0.85)
    colour = pick(rng, [(0.35, 0.36, 0.38), (0.15, 0.30, 0.60), (0.20, 0.50, 0.25), (0.70, 0.70, 0.72)])
    rim = tuple(c * 0.6 for c in colour)
    return [Circle(0, 0, r)], [
        Geom("cylinder", (r, h / 2), (0, 0, h / 2), rgba=rgba(colour)),
        Geom("cylinder", (r * 1.04, 0.02), (0, 0, h - 0.02), rgba=rgba(rim)),
    ]


def _chair(rng):
    half, seat_z, leg = 0.23, rng.uniform(0.42, 0.48), 0.015
    frame = pick(rng, [(0.12, 0.12, 0.13), (0.55, 0.56, 0.58), (0.40, 0.26, 0.14)])
    cloth = pick(rng, [(0.15, 0.20, 0.50), (0.50, 0.12, 0.12), (0.18, 0.18, 0.20), (0.25, 0.45, 0.30)])
    geoms = [
        Geom("box", (half, half, 0.03), (0, 0, seat_z), rgba=rgba(cloth)),
        Geom("box", (0.025, half, 0.22), (-half + 0.025, 0, seat_z + 0.25), rgba=rgba(cloth)),
    ]
    for sx in (-1, 1):
        for sy in (-1, 1):
            geoms.append(
                Geom(
                    "cylinder",
                    (leg, seat_z / 2),
                    (sx * (half - 0.03), sy * (half - 0.03), seat_z / 2),
                    rgba=rgba(frame),
                )
            )
    return [Box(0, 0, half, half)], geoms


def person_geoms(rng) -> tuple[float, list[Geom]]:
    height = rng.uniform(1.55, 1.9)
    trousers, shirt, skin = pick(rng, _CLOTHES), pick(rng, _CLOTHES), pick(rng, _SKIN)
    hip = 0.48 * height
    geoms = [Geom("capsule", (0.065, hip / 2 - 0.065), (0, s * 0.1, hip / 2), rgba=rgba(trousers)) for s in (-1, 1)]
    torso = 0.3 * height
    geoms.append(Geom("capsule", (0.15, torso / 2 - 0.1), (0, 0, hip + torso / 2), rgba=rgba(shirt)))
    geoms += [
        Geom("capsule", (0.045, torso / 2 - 0.05), (0, s * 0.19, hip + torso / 2), rgba=rgba(shirt)) for s in (-1, 1)
    ]
    geoms.append(Geom("sphere", (0.11,), (0, 0, height - 0.11), rgba=rgba(skin)))
    return 0.25, geoms


def _person(rng):
    radius, geoms = person_geoms(rng)
    return [Circle(0, 0, radius)], geoms


def _cone(rng):
    scale = rng.uniform(0.85, 1.15)
    orange, white = (0.95, 0.40, 0.08), (0.95, 0.95, 0.95)
    geoms = [Geom("box", (0.18 * scale, 0.18 * scale, 0.015), (0, 0, 0.015), rgba=rgba((0.1, 0.1, 0.1)))]
    z = 0.03
    for i, r in enumerate((0.15, 0.12, 0.09, 0.06, 0.035)):
        h = 0.12 * scale
        geoms.append(Geom("cylinder", (r * scale, h / 2), (0, 0, z + h / 2), rgba=rgba(white if i == 2 else orange)))
        z += h
    return [Box(0, 0, 0.18 * scale, 0.18 * scale)], geoms


def _cart(rng):
    hx, hy = rng.uniform(0.35, 0.45), rng.uniform(0.2, 0.27)
    metal = pick(rng, [(0.65, 0.67, 0.70), (0.30, 0.32, 0.36), (0.20, 0.30, 0.55)])
    geoms = [
        Geom("box", (hx, hy, 0.02), (0, 0, 0.85), rgba=rgba(metal)),
        Geom("box", (hx, hy, 0.02), (0, 0, 0.25), rgba=rgba(metal)),
        Geom("box", (hx * 0.6, hy * 0.7, 0.12), (0.05, 0, 0.99), rgba=rgba((0.15, 0.15, 0.15))),
    ]  # a device on top
    for sx in (-1, 1):
        for sy in (-1, 1):
            geoms.append(Geom("cylinder", (0.015, 0.43), (sx * (hx - 0.02), sy * (hy - 0.02), 0.43), rgba=rgba(metal)))
    return [Box(0, 0, hx, hy)], geoms


def _stool(rng):
    seat_z = rng.uniform(0.55, 0.7)
    colour = pick(rng, [(0.10, 0.10, 0.10), (0.60, 0.10, 0.10), (0.15, 0.35, 0.55)])
    chrome = (0.75, 0.75, 0.78)
    geoms = [
        Geom("cylinder", (0.18, 0.03), (0, 0, seat_z), rgba=rgba(colour)),
        Geom("cylinder", (0.025, seat_z / 2), (0, 0, seat_z / 2), rgba=rgba(chrome)),
    ]
    for k in range(5):  # star base
        a = 2 * math.pi * k / 5
        geoms.append(
            Geom("box", (0.12, 0.018, 0.02), (0.12 * math.cos(a), 0.12 * math.sin(a), 0.04), yaw=a, rgba=rgba(chrome))
        )
    return [Circle(0, 0, 0.25)], geoms


def _drum(rng):
    r, h = rng.uniform(0.2, 0.27), rng.uniform(0.7, 0.9)
    colour = pick(rng, [(0.10, 0.25, 0.65), (0.85, 0.70, 0.10), (0.15, 0.55, 0.35)])
    return [Circle(0, 0, r)], [Geom("ellipsoid", (r, r, h / 2), (0, 0, h / 2), rgba=rgba(colour))]


def _ball(rng):
    r = rng.uniform(0.25, 0.33)
    colour = pick(rng, [(0.80, 0.15, 0.50), (0.20, 0.60, 0.85), (0.60, 0.80, 0.20), (0.55, 0.30, 0.75)])
    return [Circle(0, 0, r)], [Geom("sphere", (r,), (0, 0, r), rgba=rgba(colour))]


OBSTACLE_KINDS = {
    "box": _box,
    "bin": _bin,
    "chair": _chair,
    "person": _person,
    "cone": _cone,
    "cart": _cart,
    "stool": _stool,
    "drum": _drum,
    "ball": _ball,
}


def place(footprint, geoms, x, y, yaw):
    c, s = math.cos(yaw), math.sin(yaw)

    def tf(px, py):
        return x + c * px - s * py, y + s * px + c * py

    placed = []
    for shape in footprint:
        cx, cy = tf(shape.cx, shape.cy)
        placed.append(
            Box(cx, cy, shape.half_x, shape.half_y, shape.yaw + yaw)
            if isinstance(shape, Box)
            else Circle(cx, cy, shape.radius)
        )
    moved = [replace(g, pos=(*tf(g.pos[0], g.pos[1]), g.pos[2]), yaw=g.yaw + yaw) for g in geoms]
    return placed, moved


def lateral_extent(footprint, corridor_dir: np.ndarray) -> float:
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
