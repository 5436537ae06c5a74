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
from matplotlib.transforms import ScaledTranslation  # noqa: E402

from fusionnav.figures import depth_colormap  # noqa: E402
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


def world_extent(world, margin_m: float = 0.15) -> tuple[float, float, float, float]:
    """(xmin, ymin, xmax, ymax) of everything drawn: walls and the backdrop behind them, plus `margin_m`."""
    corners = np.concatenate([_box_corners(box) for box in [*world.walls, *world.backdrop]])
    (xmin, ymin), (xmax, ymax) = corners.min(axis=0) - margin_m, corners.max(axis=0) + margin_m
    return float(xmin), float(ymin), float(xmax), float(ymax)


def draw_world(
    ax, world, show_route: bool = True, time_s: float = 0.0, label_obstacles: bool = False
) -> list[CirclePatch]:
    """Walls, obstacles (with `label_obstacles`, each named by its kind), walkers (their sweep and where they are
    at `time_s`), start, goal and route, in limits fitted to the walls; returns the walkers' discs, in
    `world.walkers` order, for moving them (`set_center`)."""
    for box in world.backdrop:
        ax.add_patch(_shape_patch(box, facecolor="0.85", edgecolor="none"))
    for box in world.walls:
        ax.add_patch(_shape_patch(box, facecolor="0.35", edgecolor="0.2", linewidth=0.5))
    for obstacle in world.obstacles:
        colour = obstacle.geoms[0].rgba[:3] if obstacle.geoms else (0.5, 0.5, 0.5)
        for shape in obstacle.footprint:
            ax.add_patch(_shape_patch(shape, facecolor=colour, edgecolor="black", linewidth=0.6))
        if label_obstacles:
            _label_obstacle(ax, obstacle)
    walker_discs = []
    for n, walker in enumerate(world.walkers):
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
                    walker.position(time_s),
                    walker.radius_m,
                    facecolor="tab:purple",
                    edgecolor="black",
                    linewidth=0.6,
                    label="person walking across" if n == 0 else None,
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
    ax.plot([], [], "o", markerfacecolor="none", markeredgecolor="black", label="start (arrow: heading)")
    xmin, ymin, xmax, ymax = world_extent(world)
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return walker_discs


def _label_obstacle(ax, obstacle) -> None:
    """The obstacle's kind, just above its footprint."""
    points = np.concatenate(
        [
            [(shape.cx, shape.cy + shape.radius)] if isinstance(shape, Circle) else _box_corners(shape)
            for shape in obstacle.footprint
        ]
    )
    ax.annotate(
        obstacle.kind,
        xy=(float(points[:, 0].mean()), float(points[:, 1].max())),
        xytext=(0, 2),
        textcoords="offset points",
        ha="center",
        va="bottom",
        fontsize=8,
        bbox=dict(boxstyle="round,pad=0.15", facecolor="white", edgecolor="none", alpha=0.75),
    )


def draw_path(ax, path_xy: np.ndarray, outcome: str, label: str | None = None) -> None:
    path_xy = np.asarray(path_xy).reshape(-1, 2)
    colour = OUTCOME_COLOURS.get(outcome, "black")
    ax.plot(path_xy[:, 0], path_xy[:, 1], color=colour, linewidth=1.6, label=label)
    if outcome == "collision" and len(path_xy):
        ax.plot(*path_xy[-1], "x", color=colour, markersize=9, markeredgewidth=2.5)


# `sim show`'s figure: a world at least this wide (x span / y span) gets the figure's width to itself above
# the two images; a squarer one stands beside them, at most MAP_MAX_IN wide or high
WIDE_WORLD_ASPECT = 2.0
VIEW_WIDTH_IN = 13.0
MAP_MAX_IN = 9.0


def save_world_view(
    world, color: np.ndarray, depth_m: np.ndarray, out_png: str | Path, max_range_m: float | None = None
) -> Path:
    """`sim show`: the map with the route and each obstacle's kind, and the colour and depth images from the
    start pose. The figure takes the world's proportions, so the map fills its panel; the legend sits under it."""
    xmin, ymin, xmax, ymax = world_extent(world)
    aspect = (xmax - xmin) / (ymax - ymin)
    image_aspect = color.shape[1] / color.shape[0]
    if aspect >= WIDE_WORLD_ASPECT:  # the map across the top, the images side by side below
        map_h = min((VIEW_WIDTH_IN - 0.8) / aspect, MAP_MAX_IN)
        image_h = (VIEW_WIDTH_IN / 2 - 0.6) / image_aspect
        fig = plt.figure(figsize=(VIEW_WIDTH_IN, map_h + image_h + 1.8), layout="constrained")
        grid = fig.add_gridspec(2, 2, height_ratios=[map_h + 0.9, image_h])
        ax_map, ax_color, ax_depth = (
            fig.add_subplot(grid[0, :]),
            fig.add_subplot(grid[1, 0]),
            fig.add_subplot(grid[1, 1]),
        )
    else:  # the map on the left, the images stacked on the right
        map_h = min(6.4, MAP_MAX_IN / aspect)
        image_w = 0.5 * map_h * image_aspect
        fig = plt.figure(figsize=(map_h * aspect + image_w + 2.0, map_h + 1.8), layout="constrained")
        grid = fig.add_gridspec(2, 2, width_ratios=[map_h * aspect + 0.8, image_w + 1.0])
        ax_map, ax_color, ax_depth = (
            fig.add_subplot(grid[:, 0]),
            fig.add_subplot(grid[0, 1]),
            fig.add_subplot(grid[1, 1]),
        )
    draw_world(ax_map, world, label_obstacles=True)
    under_the_x_label = ax_map.transAxes + ScaledTranslation(0, -0.5, fig.dpi_scale_trans)  # 0.5 in below the axes
    ax_map.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, 0), bbox_transform=under_the_x_label, ncols=4)
    ax_map.set_title(
        f"{world.family} world, seed {world.seed}:"
        + ("\n" if aspect < WIDE_WORLD_ASPECT else " ")  # a narrow map panel takes the title on two lines
        + f"{world.length_m:.1f} m long, {world.width_m:.2f} m wide, {len(world.obstacles)} obstacles"
        + (f", {len(world.walkers)} walking" if world.walkers else "")
    )
    ax_color.imshow(color)
    ax_color.set_title(f"colour from the start pose ({color.shape[1]}x{color.shape[0]})")
    shown = np.ma.masked_where(depth_m <= 0, depth_m)
    image = ax_depth.imshow(shown, cmap=depth_colormap(), vmin=0, vmax=max_range_m or float(np.nanmax(depth_m) or 1))
    fig.colorbar(image, ax=ax_depth, label="depth (m); black = no reading", shrink=0.9)
    ax_depth.set_title("depth from the start pose")
    for ax in (ax_color, ax_depth):
        ax.axis("off")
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
