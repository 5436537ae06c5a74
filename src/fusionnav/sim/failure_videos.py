"""Videos of failed closed-loop trials: what the policy saw, what it commanded, and where that led.

`write_failure_videos(policy, summary, out_dir, count)` replays the first `count` failed trials
of a `TrialSummary` with recording on (a trial depends only on its seed, so the replay drives
the same path again; each video records whether it did) and writes one MP4 per trial into
`out_dir`, `seed-SEED-CLASS.mp4`: one frame per control step, at the control rate (real time).
A frame shows

- the colour and depth frames exactly as the policy got them (after modality masking),
- the policy's angular velocity so far beside the demonstrator's noise-free decision at the same
  poses (`Demonstrator.decide`: what it would have commanded there; `fusionnav navigate` passes
  the settings of the demonstrator that labelled the run's training data), and
- the path so far over the world map, walkers where they were at that moment; the last frame
  marks where the trial ended.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle as CirclePatch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from fusionnav.errors import UserError  # noqa: E402
from fusionnav.figures import depth_colormap  # noqa: E402
from fusionnav.sim.camera import DEPTH_SCALE_M, CameraParams, SensorParams  # noqa: E402
from fusionnav.sim.demonstrator import Demonstrator, DemonstratorParams  # noqa: E402
from fusionnav.sim.failures import check_failure_class  # noqa: E402
from fusionnav.sim.plots import OUTCOME_COLOURS, draw_world  # noqa: E402
from fusionnav.sim.robot import COLLISION, RobotParams  # noqa: E402
from fusionnav.sim.trials import TrialResult, TrialSummary, drive_trial, trial_settings  # noqa: E402
from fusionnav.sim.world_params import WorldParams  # noqa: E402
from fusionnav.sim.worlds import generate_world  # noqa: E402
from fusionnav.video import mp4_writer  # noqa: E402

FRAME_SIZE_PX = (1280, 720)  # multiples of 16, as H.264 wants
FRAME_DPI = 100


@dataclass
class FailureVideo:
    seed: int
    failure: str
    path: Path
    frames: int  # one per control step of the replay
    reproduced: bool  # the replay ended as the trial had: same outcome, failure class and path


def write_failure_videos(
    policy,
    summary: TrialSummary,
    out_dir: str | Path,
    count: int,
    failure: str | None = None,
    world: WorldParams | dict | None = None,
    camera: CameraParams | None = None,
    sensor: SensorParams | None = None,
    robot: RobotParams | None = None,
    time_limit_factor: float = 1.5,
    progress: bool = True,
    demonstrator: DemonstratorParams | None = None,
) -> list[FailureVideo]:
    """One MP4 for each of the first `count` failed trials of `summary` (only those of class
    `failure` when given), replayed by `policy` with the settings the trials ran with. The video's
    reference is `demonstrator`'s decision (the one that labelled the policy's training data,
    `record.recorded_demonstrator`; by default the default demonstrator's)."""
    if count < 0:
        raise UserError(f"the number of failure videos must be >= 0, got {count}")
    if failure is not None:
        check_failure_class(failure)
    params, camera, sensor, robot, _ = trial_settings(
        summary.family,
        summary.trials,
        summary.seed_start,
        summary.modality,
        world,
        camera,
        sensor,
        robot,
        time_limit_factor,
    )
    chosen = [r for r in summary.results if r.failure is not None and failure in (None, r.failure)][:count]
    videos = []
    for result in tqdm(chosen, unit="video", desc="failure videos", disable=not progress):
        out_path = Path(out_dir) / f"seed-{result.seed}-{result.failure}.mp4"
        frames = _FailureFrames(
            generate_world(summary.family, result.seed, params, robot.radius_m),
            result,
            f"{summary.policy} [{summary.modality}]",
            camera,
            sensor,
            robot,
            demonstrator or DemonstratorParams(),
        )
        try:
            with mp4_writer(out_path, FRAME_SIZE_PX, fps=robot.control_hz) as send:
                frames.send = send
                _, replayed = drive_trial(
                    policy,
                    summary.family,
                    result.seed,
                    params,
                    camera,
                    sensor,
                    robot,
                    summary.modality,
                    time_limit_factor,
                    on_step=frames.step,
                )
                frames.finish(replayed)
        finally:
            plt.close(frames.fig)
        same = (replayed.outcome, replayed.failure, replayed.path) == (result.outcome, result.failure, result.path)
        videos.append(FailureVideo(result.seed, result.failure, out_path, frames.count, same))
    return videos


class _FailureFrames:
    """The figure of one failure video, redrawn once per control step: the still parts are drawn
    once, the moving ones (images, traces, robot, walkers, caption) over them every frame. A step's
    frame is sent when the next step begins (or the trial ends), so the last one can show where
    the trial ended."""

    def __init__(
        self,
        world,
        result: TrialResult,
        policy_label: str,
        camera: CameraParams,
        sensor: SensorParams,
        robot: RobotParams,
        demonstrator: DemonstratorParams,
    ):
        self.world, self.result, self.robot = world, result, robot
        self.demonstrator = Demonstrator(world, demonstrator, robot)
        self.send = None  # the video's send(frame), set before the first step
        self.count = 0
        self._pending, self._background = None, None
        self._times, self._commands, self._decisions, self._poses = [], [], [], []
        self._caption = (
            f"{policy_label} in {world.family} world {result.seed}: {result.outcome}, "
            f"{result.failure} at {result.time_s:.1f} s"
        )

        width, height = FRAME_SIZE_PX
        self.fig = plt.figure(figsize=(width / FRAME_DPI, height / FRAME_DPI), dpi=FRAME_DPI)
        ax_color, ax_depth, ax_rate, ax_map = self._layout(world)
        self.heading = self.fig.suptitle("", fontsize=11)
        self.color_image = ax_color.imshow(
            np.zeros((camera.height, camera.width, 3), np.uint8), interpolation="nearest"
        )
        ax_color.set_title(f"colour the policy got ({camera.width}×{camera.height})", fontsize=9)
        max_range_m = sensor.max_range_m or 8.0
        self.depth_image = ax_depth.imshow(
            np.ma.masked_all((camera.height, camera.width)),
            interpolation="nearest",
            cmap=depth_colormap(),
            vmin=0,
            vmax=max_range_m,
        )
        ax_depth.set_title(f"depth the policy got (0–{max_range_m:g} m; black: none)", fontsize=9)
        for ax in (ax_color, ax_depth):
            ax.set_xticks([])
            ax.set_yticks([])

        limit = robot.max_angular_velocity_radps
        ax_rate.axhline(limit, color="0.6", linestyle=":", linewidth=1)
        ax_rate.axhline(-limit, color="0.6", linestyle=":", linewidth=1, label="clip limit")
        (self.policy_line,) = ax_rate.plot([], [], color="tab:red", linewidth=1.4, label="policy")
        (self.demonstrator_line,) = ax_rate.plot(
            [], [], color="tab:blue", linewidth=1.2, linestyle="--", label="demonstrator, same pose"
        )
        ax_rate.set_xlim(0, max(result.time_s, robot.dt_s))
        ax_rate.set_ylim(-1.35 * limit, 1.35 * limit)
        ax_rate.set_xlabel("time (s)", fontsize=8)
        ax_rate.set_ylabel("angular velocity (rad/s)", fontsize=8)
        ax_rate.tick_params(labelsize=7)
        ax_rate.grid(alpha=0.3)
        ax_rate.legend(fontsize=7, loc="upper left", ncol=3)

        self.walker_discs = draw_world(ax_map, world)
        colour = OUTCOME_COLOURS.get(result.outcome, "black")
        (self.path_line,) = ax_map.plot([], [], color=colour, linewidth=1.8, label=f"path ({result.outcome})")
        self.robot_disc = ax_map.add_patch(
            CirclePatch(world.start[:2], robot.radius_m, facecolor=colour, alpha=0.5, edgecolor="black", linewidth=0.8)
        )
        (self.heading_line,) = ax_map.plot([], [], color="black", linewidth=1.5)
        (self.end_marker,) = ax_map.plot([], [], "x", color=colour, markersize=11, markeredgewidth=3)
        ax_map.legend(fontsize=7, loc="best")
        ax_map.tick_params(labelsize=7)
        ax_map.set_title("top-down: path so far, walkers where they are now", fontsize=9)
        self._moving = [
            self.color_image,
            self.depth_image,
            self.policy_line,
            self.demonstrator_line,
            self.path_line,
            self.robot_disc,
            self.heading_line,
            self.end_marker,
            *self.walker_discs,
            self.heading,
        ]
        for artist in self._moving:
            artist.set_animated(True)

    def _layout(self, world) -> tuple:
        """(colour, depth, angular velocity, map) axes: a long, flat map below the rest, any other beside it."""
        xmin, ymin, xmax, ymax = world.bounds(margin_m=0.2)
        if (xmax - xmin) / (ymax - ymin) >= 2.2:
            grid = self.fig.add_gridspec(
                2, 3, height_ratios=[1, 1.6], left=0.05, right=0.985, bottom=0.07, top=0.88, hspace=0.3, wspace=0.18
            )
            return (
                self.fig.add_subplot(grid[0, 0]),
                self.fig.add_subplot(grid[0, 1]),
                self.fig.add_subplot(grid[0, 2]),
                self.fig.add_subplot(grid[1, :]),
            )
        outer = self.fig.add_gridspec(
            1, 2, width_ratios=[1.05, 1], left=0.05, right=0.99, bottom=0.08, top=0.88, wspace=0.12
        )
        left = outer[0].subgridspec(2, 2, height_ratios=[0.75, 1.25], hspace=0.3, wspace=0.05)
        return (
            self.fig.add_subplot(left[0, 0]),
            self.fig.add_subplot(left[0, 1]),
            self.fig.add_subplot(left[1, :]),
            self.fig.add_subplot(outer[1]),
        )

    def step(self, pose, time_s: float, color: np.ndarray, depth: np.ndarray, command: float) -> None:
        """`drive_trial`'s on_step: keep this step, send the one before."""
        if self._pending is not None:
            self._send(*self._pending, end_xy=None)
        self.demonstrator.observe(pose, time_s)
        self._pending = (pose, time_s, color.copy(), depth.copy(), command, self.demonstrator.decide(pose))

    def finish(self, replayed: TrialResult) -> None:
        """Send the last step's frame, the path drawn on to where the replay ended."""
        if self._pending is not None:
            self._send(*self._pending, end_xy=replayed.path[-1])

    def _send(self, pose, time_s, color, depth, command, decision, end_xy) -> None:
        self._times.append(time_s)
        self._commands.append(command if math.isfinite(command) else np.nan)
        self._decisions.append(decision)
        self._poses.append((pose.x_m, pose.y_m))
        self.color_image.set_data(color)
        self.depth_image.set_data(np.ma.masked_equal(depth, 0).astype(np.float32) * DEPTH_SCALE_M)
        self.policy_line.set_data(self._times, self._commands)
        self.demonstrator_line.set_data(self._times, self._decisions)
        path = np.array(self._poses + ([tuple(end_xy)] if end_xy is not None else []))
        self.path_line.set_data(path[:, 0], path[:, 1])
        x, y = path[-1]
        theta = pose.theta_rad if end_xy is None else math.atan2(y - pose.y_m, x - pose.x_m)  # the last step's way
        self.robot_disc.set_center((x, y))
        reach = 1.6 * self.robot.radius_m
        self.heading_line.set_data([x, x + reach * math.cos(theta)], [y, y + reach * math.sin(theta)])
        if end_xy is not None and self.result.outcome == COLLISION:
            self.end_marker.set_data([x], [y])
        for disc, walker in zip(self.walker_discs, self.world.walkers):
            disc.set_center(walker.position(time_s))
        shown = f"{command:+.2f}" if math.isfinite(command) else str(command)
        self.heading.set_text(
            f"{self._caption}\nt = {time_s:5.1f} s   policy {shown} rad/s   demonstrator {decision:+.2f} rad/s"
        )
        canvas = self.fig.canvas
        if self._background is None:
            canvas.draw()  # the still parts
            self._background = canvas.copy_from_bbox(self.fig.bbox)
        canvas.restore_region(self._background)
        for artist in self._moving:
            (artist.axes or self.fig).draw_artist(artist)
        self.send(np.asarray(canvas.buffer_rgba())[:, :, :3])
        self.count += 1
