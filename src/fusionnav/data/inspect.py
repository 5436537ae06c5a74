"""Look at a dataset before training on it: a text summary, a contact sheet PNG, an MP4.

episodes, problems = open_dataset(root)
print(describe_dataset(root, episodes, problems))
write_contact_sheet(episodes[0], "sheet.png")
write_video(episodes[0], "episode.mp4")   # needs imageio-ffmpeg
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
from tqdm import tqdm

from fusionnav.data.episodes import DatasetError, Episode, list_episodes
from fusionnav.errors import UserError
from fusionnav.figures import depth_colormap

HISTOGRAM_BINS = 11
HISTOGRAM_WIDTH = 40


def open_dataset(root: str | Path) -> tuple[list[Episode], list[str]]:
    """The readable, non-empty episodes and one line per broken episode (so one bad episode hides nothing)."""
    root = Path(root)
    try:
        return list_episodes(root), []
    except DatasetError as err:
        episodes_dir = root / "episodes"
        if not (root / "dataset.json").is_file() or not episodes_dir.is_dir():
            raise
        episodes, problems = [], []
        for path in sorted(p for p in episodes_dir.iterdir() if p.is_dir()):
            try:
                episode = Episode(path)
            except DatasetError as broken:
                problems.append(str(broken))
                continue
            if len(episode):
                episodes.append(episode)
        if not problems:
            raise err from None
        return episodes, problems


def find_episode(episodes: list[Episode], key: str) -> Episode:
    """An episode by its number in `data info` or by its name."""
    if key.isdigit():
        if int(key) < len(episodes):
            return episodes[int(key)]
        raise UserError(
            f"there is no episode {key}: the dataset has {len(episodes)} (numbered 0 to {len(episodes) - 1})"
        )
    for episode in episodes:
        if episode.name == key:
            return episode
    names = ", ".join(e.name for e in episodes[:5]) + (", ..." if len(episodes) > 5 else "")
    raise UserError(f"there is no episode named {key!r}; the dataset has {names} (see 'fusionnav data info')")


def frame_rate_hz(episode: Episode) -> float:
    """Median frame rate from the timestamps (0 if it cannot be told)."""
    steps = np.diff(episode.timestamps_s)
    steps = steps[steps > 0]
    return float(1.0 / np.median(steps)) if steps.size else 0.0


def _duration(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, seconds = divmod(int(round(seconds)), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min" if hours else f"{minutes} min {seconds:02d} s"


def label_histogram(values: np.ndarray, bins: int = HISTOGRAM_BINS, width: int = HISTOGRAM_WIDTH) -> list[str]:
    """Text histogram lines, one per bin: range, bar, count and share."""
    values = np.asarray(values, dtype=np.float64)
    low, high = float(values.min()), float(values.max())
    if high - low < 1e-9:
        return [f"  {low:+.3f}            {'#' * width}  {values.size:6d} (100.0%)"]
    counts, edges = np.histogram(values, bins=bins, range=(low, high))
    peak = counts.max()
    lines = []
    for count, left, right in zip(counts, edges[:-1], edges[1:], strict=True):
        bar = "#" * int(round(width * count / peak))
        lines.append(f"  {left:+.3f} .. {right:+.3f}  {bar:<{width}}  {count:6d} ({100 * count / values.size:5.1f}%)")
    return lines


def describe_dataset(root: str | Path, episodes: list[Episode], problems: list[str] = ()) -> str:
    """The `fusionnav data info` report."""
    frames = sum(len(e) for e in episodes)
    lines = [
        f"{root}: {len(episodes)} episodes, {frames} frames, {_duration(sum(e.duration_s for e in episodes))} recorded"
    ]
    by_source = Counter()
    frames_by_source = Counter()
    for episode in episodes:
        by_source[episode.meta.source] += 1
        frames_by_source[episode.meta.source] += len(episode)
    lines.append(
        "sources: "
        + ", ".join(
            f"{source} {by_source[source]} episodes / {frames_by_source[source]} frames" for source in sorted(by_source)
        )
    )
    header = ("#", "episode", "source", "environment", "frames", "duration", "rate", "size", "intrinsics")
    rows = []
    for number, episode in enumerate(episodes):
        meta = episode.meta
        height, width = meta.color_shape[:2]
        intr = meta.intrinsics
        rows.append(
            (
                str(number),
                episode.name,
                meta.source,
                meta.environment or "-",
                str(len(episode)),
                _duration(episode.duration_s),
                f"{frame_rate_hz(episode):.1f} Hz",
                f"{width}x{height}",
                f"fx {intr.fx:.1f}" if intr else "-",
            )
        )
    widths = [max(len(row[i]) for row in (header, *rows)) for i in range(len(header))]
    numeric = {0, 4, 5, 6}
    for row in (header, *rows):
        lines.append(
            "  "
            + "  ".join(
                cell.rjust(w) if i in numeric else cell.ljust(w)
                for i, (cell, w) in enumerate(zip(row, widths, strict=True))
            ).rstrip()
        )
    if episodes:
        angular = np.concatenate([e.angular_velocity_radps for e in episodes])
        linear = np.concatenate([e.linear_velocity_mps for e in episodes])
        lines.append(
            f"angular velocity labels (rad/s), {angular.size} frames: "
            f"mean {angular.mean():+.3f}, std {angular.std():.3f}, "
            f"{np.mean(angular == 0) * 100:.1f}% exactly 0"
        )
        lines.extend(label_histogram(angular))
        lines.append(
            f"linear velocity labels (m/s): min {linear.min():.3f}, mean {linear.mean():.3f}, max {linear.max():.3f}"
        )
    if problems:
        lines.append(f"{len(problems)} broken episodes (left out above):")
        lines.extend(f"  {problem}" for problem in problems)
    return "\n".join(lines)


def _frame_indices(episode: Episode, count: int) -> np.ndarray:
    return np.unique(np.linspace(0, len(episode) - 1, num=min(count, len(episode))).round().astype(int))


def _depth_m(episode: Episode, index: int) -> np.ma.MaskedArray:
    depth = np.asarray(episode.depth[index])
    return np.ma.masked_equal(depth, 0).astype(np.float32) * episode.meta.depth_scale_m


def _depth_limit_m(episode: Episode, indices: np.ndarray) -> float:
    valid = np.concatenate([np.asarray(episode.depth[i]).ravel() for i in indices])
    valid = valid[valid > 0]
    return float(np.percentile(valid, 99) * episode.meta.depth_scale_m) if valid.size else 1.0


def _title(episode: Episode) -> str:
    meta = episode.meta
    return (
        f"{episode.name}  |  {meta.source}, {meta.environment or 'no environment'}  |  "
        f"{len(episode)} frames, {_duration(episode.duration_s)}"
    )


def _steering_arrow(ax, width: int, height: int, angular: float, scale: float) -> None:
    """An arrow from the bottom centre leaning the way the label turns (left for positive, ROS convention)."""
    lean = np.clip(angular / scale, -1, 1) * np.pi / 3 if scale > 0 else 0.0
    length = 0.3 * height
    x0, y0 = width / 2, height - 2
    ax.annotate(
        "",
        xy=(x0 - length * np.sin(lean), y0 - length * np.cos(lean)),
        xytext=(x0, y0),
        arrowprops={"arrowstyle": "-|>", "color": "white", "lw": 2},
    )


def write_contact_sheet(episode: Episode, out_path: str | Path, frames: int = 12, columns: int = 6) -> Path:
    """A PNG grid of evenly spaced frames (color over depth, with their labels) above the label trace."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_path = Path(out_path)
    indices = _frame_indices(episode, frames)
    columns = min(columns, len(indices))
    rows = -(-len(indices) // columns)
    height, width = episode.meta.color_shape[:2]
    tile_w = 2.6
    tile_h = tile_w * height / width
    trace_h = 2.0
    fig = plt.figure(
        figsize=(columns * tile_w + 0.8, rows * (2 * tile_h + 0.6) + trace_h + 0.8), dpi=110, layout="constrained"
    )
    grid = fig.add_gridspec(2 * rows + 1, columns, height_ratios=[tile_h] * (2 * rows) + [trace_h])
    vmax = _depth_limit_m(episode, indices)
    scale = float(np.abs(episode.angular_velocity_radps).max())
    cmap = depth_colormap()
    depth_image = None
    for n, index in enumerate(indices):
        row, col = divmod(n, columns)
        angular = episode.angular_velocity_radps[index]
        ax_color = fig.add_subplot(grid[2 * row, col])
        ax_color.imshow(np.asarray(episode.color[index]))
        _steering_arrow(ax_color, width, height, angular, scale)
        ax_color.set_title(f"#{index}  t={episode.timestamps_s[index] - episode.timestamps_s[0]:.1f} s", fontsize=8)
        ax_depth = fig.add_subplot(grid[2 * row + 1, col])
        depth_image = ax_depth.imshow(_depth_m(episode, index), cmap=cmap, vmin=0, vmax=vmax)
        ax_depth.set_xlabel(f"ω {angular:+.3f} rad/s   v {episode.linear_velocity_mps[index]:.2f} m/s", fontsize=8)
        for ax in (ax_color, ax_depth):
            ax.set_xticks([])
            ax.set_yticks([])
    bar = fig.colorbar(depth_image, ax=fig.axes, fraction=0.02, pad=0.01, shrink=0.6)
    bar.set_label("depth (m); black = invalid", fontsize=8)
    trace = fig.add_subplot(grid[2 * rows, :])
    time_s = episode.timestamps_s - episode.timestamps_s[0]
    trace.plot(time_s, episode.angular_velocity_radps, lw=1, color="tab:blue")
    trace.scatter(time_s[indices], episode.angular_velocity_radps[indices], color="tab:red", zorder=3, s=14)
    for index in indices:
        trace.annotate(
            f"#{index}",
            (time_s[index], episode.angular_velocity_radps[index]),
            fontsize=6,
            textcoords="offset points",
            xytext=(0, 4),
            ha="center",
        )
    trace.set_xlabel("time (s)")
    trace.set_ylabel("angular velocity (rad/s)")
    trace.grid(alpha=0.3)
    fig.suptitle(_title(episode), fontsize=10)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path)
    plt.close(fig)
    return out_path


def write_video(episode: Episode, out_path: str | Path, fps: float | None = None, progress: bool = True) -> Path:
    """An MP4 (H.264) of every frame: color with a steering arrow beside depth, labels on top."""
    try:
        import imageio_ffmpeg
    except ImportError:
        raise UserError(
            "writing an MP4 needs the imageio-ffmpeg package: pip install imageio-ffmpeg "
            "(or write a .png contact sheet)"
        ) from None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_path = Path(out_path)
    fps = fps or min(max(round(frame_rate_hz(episode)), 1), 30)
    height, width = episode.meta.color_shape[:2]
    dpi = 100
    fig_w_px = int(16 * np.ceil(np.clip(2 * width, 640, 1280) / 16))
    fig_h_px = int(16 * np.ceil((fig_w_px / 2 * height / width + 60) / 16))  # H.264 wants multiples of 16
    fig, (ax_color, ax_depth) = plt.subplots(1, 2, figsize=(fig_w_px / dpi, fig_h_px / dpi), dpi=dpi)
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=1 - 50 / fig_h_px, wspace=0.02)
    all_frames = np.arange(len(episode))
    color_image = ax_color.imshow(np.asarray(episode.color[0]))
    depth_image = ax_depth.imshow(
        _depth_m(episode, 0), cmap=depth_colormap(), vmin=0, vmax=_depth_limit_m(episode, _frame_indices(episode, 50))
    )
    for ax in (ax_color, ax_depth):
        ax.set_xticks([])
        ax.set_yticks([])
    heading = fig.suptitle("", fontsize=11)
    scale = float(np.abs(episode.angular_velocity_radps).max())
    out_path.parent.mkdir(parents=True, exist_ok=True)
    writer = imageio_ffmpeg.write_frames(
        str(out_path),
        (fig_w_px, fig_h_px),
        fps=fps,
        codec="libx264",
        pix_fmt_out="yuv420p",
        macro_block_size=16,
        quality=7,
    )
    writer.send(None)
    try:
        for index in tqdm(all_frames, unit=" frames", desc=out_path.name, disable=None if progress else True):
            angular = episode.angular_velocity_radps[index]
            color_image.set_data(np.asarray(episode.color[index]))
            depth_image.set_data(_depth_m(episode, index))
            for arrow in ax_color.texts:
                arrow.remove()
            _steering_arrow(ax_color, width, height, angular, scale)
            time_s = episode.timestamps_s[index] - episode.timestamps_s[0]
            heading.set_text(
                f"{_title(episode)}\n#{index}  t={time_s:.2f} s"
                f"   ω {angular:+.3f} rad/s   v {episode.linear_velocity_mps[index]:.2f} m/s"
            )
            fig.canvas.draw()
            writer.send(np.ascontiguousarray(np.asarray(fig.canvas.buffer_rgba())[:, :, :3]))
    finally:
        writer.close()
        plt.close(fig)
    return out_path
