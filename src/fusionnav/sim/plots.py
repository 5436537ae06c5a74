"""Top-down world maps, the robot's views and trial path plots (like the paper's Fig. 8–10)."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle as CirclePatch  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from fusionnav.sim.geometry import Box, Circle  # noqa: E402

OUTCOME_COLOURS = {"goal": "tab:green", "collision": "tab:red", "timeout": "tab:orange"}


def _box_corners(box: Box) -> np.ndarray:
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [box.half_x, box.half_y]
    return local @ np.array([[c, s], [-s, c]]) + [box.cx, box.cy]


def _shape_patch(shape, **style):
    if isinstance(shape, Circle):
        return CirclePatch((shape.cx, shape.cy), shape.radius, **style)
    return Polygon(_box_corners(shape), closed=True, **style)


def draw_world(ax, world, show_route: bool = True, time_s: float = 0.0) -> list[CirclePatch]:
    """Walls, obstacles, walkers (their sweep and where they are at `time_s`), start, goal and route;
    returns the walkers' discs, in `world.walkers` order, for moving them (`set_center`)."""
    for box in world.backdrop:
        ax.add_patch(_shape_patch(box, facecolor="0.85", edgecolor="none"))
    for box in world.walls:
        ax.add_patch(_shape_patch(box, facecolor="0.35", edgecolor="0.2", linewidth=0.5))
    for obstacle in world.obstacles:
        colour = obstacle.geoms[0].rgba[:3] if obstacle.geoms else (0.5, 0.5, 0.5)
        for shape in obstacle.footprint:
            ax.add_patch(_shape_patch(shape, facecolor=colour, edgecolor="black", linewidth=0.6))
    walker_discs = []
    for walker in world.walkers:
        ax.plot(
            *zip(walker.a, walker.b),
            color="tab:purple",
            alpha=0.25,
            linewidth=2 * 72 * walker.radius_m / 2,
            solid_capstyle="round",
        )
        walker_discs.append(
            ax.add_patch(
                CirclePatch(
                    walker.position(time_s), walker.radius_m, facecolor="tab:purple", edgecolor="black", linewidth=0.6
                )
            )
        )
    if show_route:
        route = world.plan().route
        if len(route):
            ax.plot(route[:, 0], route[:, 1], "--", color="tab:blue", linewidth=1, label="demonstrator route")
    (gx0, gy0), (gx1, gy1) = world.goal
    ax.plot([gx0, gx1], [gy0, gy1], color="tab:green", linewidth=2.5, label="goal line")
    x, y, theta = world.start
    ax.annotate(
        "",
        xy=(x + 0.45 * math.cos(theta), y + 0.45 * math.sin(theta)),
        xytext=(x, y),
        arrowprops=dict(arrowstyle="-|>", color="black", linewidth=1.5),
    )
    ax.add_patch(CirclePatch((x, y), 0.18, facecolor="none", edgecolor="black", linewidth=1))
    xmin, ymin, xmax, ymax = world.bounds(margin_m=0.2)
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return walker_discs


def draw_path(ax, path_xy: np.ndarray, outcome: str, label: str | None = None) -> None:
    path_xy = np.asarray(path_xy).reshape(-1, 2)
    colour = OUTCOME_COLOURS.get(outcome, "black")
    ax.plot(path_xy[:, 0], path_xy[:, 1], color=colour, linewidth=1.6, label=label)
    if outcome == "collision" and len(path_xy):
        ax.plot(*path_xy[-1], "x", color=colour, markersize=9, markeredgewidth=2.5)


def save_world_view(
    world, color: np.ndarray, depth_m: np.ndarray, out_png: str | Path, max_range_m: float | None = None
) -> Path:
    """`sim show`: the map with the route, and the colour and depth images from the start pose."""
    fig = plt.figure(figsize=(13, 6.5), constrained_layout=True)
    grid = fig.add_gridspec(2, 2, width_ratios=[1.15, 1])
    ax_map = fig.add_subplot(grid[:, 0])
    draw_world(ax_map, world)
    ax_map.legend(loc="best", fontsize=8)
    ax_map.set_title(
        f"{world.family} world, seed {world.seed}: {world.length_m:.1f} m long, "
        f"{world.width_m:.2f} m wide, obstacles: {len(world.obstacles) + len(world.walkers)}"
    )
    ax_color = fig.add_subplot(grid[0, 1])
    ax_color.imshow(color)
    ax_color.set_title(f"colour from the start pose ({color.shape[1]}x{color.shape[0]})")
    ax_color.axis("off")
    ax_depth = fig.add_subplot(grid[1, 1])
    shown = np.ma.masked_where(depth_m <= 0, depth_m)
    cmap = plt.get_cmap("viridis").with_extremes(bad="black")
    image = ax_depth.imshow(shown, cmap=cmap, vmin=0, vmax=max_range_m or float(np.nanmax(depth_m) or 1))
    fig.colorbar(image, ax=ax_depth, label="depth (m); black = no reading", shrink=0.9)
    ax_depth.set_title("depth from the start pose")
    ax_depth.axis("off")
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png


def save_trial_paths(panels: list[tuple], out_png: str | Path, title: str, columns: int = 4) -> Path:
    """One map per trial with its path: `panels` holds (world, path_xy, outcome, caption) tuples."""
    rows = max(1, math.ceil(len(panels) / columns))
    cols = min(columns, max(1, len(panels)))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.8 * rows), squeeze=False, constrained_layout=True)
    for ax in axes.ravel():
        ax.set_visible(False)
    for ax, (world, path_xy, outcome, caption) in zip(axes.ravel(), panels):
        ax.set_visible(True)
        draw_world(ax, world)
        draw_path(ax, path_xy, outcome, label=f"path ({outcome})")
        ax.set_title(caption, fontsize=9)
        ax.tick_params(labelsize=7)
        ax.xaxis.label.set_size(8)
        ax.yaxis.label.set_size(8)
    fig.suptitle(title)
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=90)
    plt.close(fig)
    return out_png
