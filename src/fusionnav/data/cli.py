"""`fusionnav data info|show|close|export-lerobot` and `fusionnav import-lerobot`: check a dataset, close an
interrupted recording, and move a dataset to and from LeRobot's format (`fusionnav import-bag`, which builds
one from bags, is in fusionnav.ros.cli)."""

from __future__ import annotations

import argparse
from pathlib import Path

from fusionnav.errors import UserError

INFO_DESCRIPTION = """\
Summarize a dataset: its episodes (number, name, source, environment, frames, duration,
frame rate, image size, intrinsics) and a histogram of the angular-velocity labels, so you
see before training whether the data holds enough turns both ways. Broken episodes are
listed, and make the command exit with status 1.
"""

SHOW_DESCRIPTION = """\
Draw one episode to check it by eye: a contact sheet PNG of evenly spaced frames (color with
a steering arrow over depth, each with its labels, above the angular velocity over time), or
an MP4 of every frame (needs: pip install imageio-ffmpeg). The --out suffix picks which.

  fusionnav data show data/lab --episode 0 --out sheet.png
  fusionnav data show data/lab --episode run_3 --out run_3.mp4
"""


EXPORT_DESCRIPTION = """\
Write a dataset as a LeRobot dataset (format v3.0, as LeRobot 0.4 writes it), loadable with
lerobot.datasets.lerobot_dataset.LeRobotDataset: color as an AV1 MP4 (observation.images.color),
depth as lossless 16-bit PNGs (observation.images.depth), the commanded (angular, linear)
velocity as the action, intrinsics and depth scale in meta/info.json. Needs the lerobot extra:
pip install 'fusionnav[lerobot]'.

  fusionnav data export-lerobot data/sim --out lerobot/sim
"""

IMPORT_DESCRIPTION = """\
Read a LeRobot dataset (format v3.x) into fusionnav episodes: one episode per LeRobot episode.
It needs a color feature (video or image), 16-bit depth images and an action whose names hold
angular_velocity_radps and linear_velocity_mps, as 'fusionnav data export-lerobot' writes.
Nothing is written unless every episode reads cleanly. Needs: pip install 'fusionnav[lerobot]'.

  fusionnav import-lerobot lerobot/sim --out data/sim-again
"""


def register(subparsers, formatter_class) -> None:
    """Add `data` (info, close, show, export-lerobot) and `import-lerobot`."""
    importer = subparsers.add_parser(
        "import-lerobot",
        help="LeRobot dataset -> episodes",
        description=IMPORT_DESCRIPTION,
        formatter_class=formatter_class,
    )
    importer.add_argument(
        "lerobot_dir", type=Path, metavar="DIR", help="LeRobot dataset directory (holds meta/info.json)"
    )
    importer.add_argument(
        "--out",
        required=True,
        type=Path,
        metavar="DATA",
        help="dataset directory (created if new; an existing fusionnav dataset gains episodes)",
    )
    importer.add_argument("--prefix", default="", help="put this before each episode name")
    importer.add_argument("--color-key", default="observation.images.color", help="the LeRobot feature holding color")
    importer.add_argument("--depth-key", default="observation.images.depth", help="the LeRobot feature holding depth")
    importer.add_argument(
        "--depth-scale-m",
        type=float,
        default=None,
        help="metres per depth unit; default: the dataset's own (info.json), else 0.001",
    )
    importer.set_defaults(func=_run_import_lerobot)

    data = subparsers.add_parser(
        "data",
        help="inspect a dataset: summary, contact sheet, video; export it to LeRobot",
        formatter_class=formatter_class,
        description="Inspect a dataset before training. See 'fusionnav data SUBCOMMAND --help'.",
    )
    commands = data.add_subparsers(dest="data_command", metavar="SUBCOMMAND")
    commands.required = True

    info = commands.add_parser(
        "info",
        help="episodes, frames, durations, sources, label histogram",
        description=INFO_DESCRIPTION,
        formatter_class=formatter_class,
    )
    info.add_argument("data", type=Path, metavar="DATA", help="dataset directory")
    info.set_defaults(func=_run_info)

    close = commands.add_parser(
        "close",
        help="keep the frames of episodes whose recording was cut short",
        description="An episode whose recorder was killed (or hit a full disk) stays marked unfinished, and every "
        "command refuses it. This marks each such episode of DATA complete with the frames it holds, "
        "dropping a frame that was cut in the middle.",
        formatter_class=formatter_class,
    )
    close.add_argument("data", type=Path, metavar="DATA", help="dataset directory")
    close.set_defaults(func=_run_close)

    show = commands.add_parser(
        "show",
        help="contact sheet PNG or MP4 of one episode",
        description=SHOW_DESCRIPTION,
        formatter_class=formatter_class,
    )
    show.add_argument("data", type=Path, metavar="DATA", help="dataset directory")
    show.add_argument("--episode", default="0", metavar="K", help="episode number (from 'data info') or name")
    show.add_argument("--out", required=True, type=Path, metavar="FILE", help="a .png contact sheet or an .mp4 video")
    show.add_argument("--frames", type=int, default=12, metavar="N", help="frames on the contact sheet")
    show.add_argument("--fps", type=float, default=None, help="video frame rate; default: the episode's own")
    show.set_defaults(func=_run_show)

    export = commands.add_parser(
        "export-lerobot",
        help="write the dataset as a LeRobot dataset (v3.0)",
        description=EXPORT_DESCRIPTION,
        formatter_class=formatter_class,
    )
    export.add_argument("data", type=Path, metavar="DATA", help="dataset directory")
    export.add_argument(
        "--out", required=True, type=Path, metavar="DIR", help="new (or empty) LeRobot dataset directory"
    )
    export.add_argument("--fps", type=int, default=None, help="frame rate, Hz; default: the episodes' median, rounded")
    export.add_argument(
        "--task", default="drive forward and avoid the obstacles", help="the task text every frame is labelled with"
    )
    export.set_defaults(func=_run_export_lerobot)


def _run_info(args: argparse.Namespace) -> int:
    from fusionnav.data.inspect import describe_dataset, open_dataset

    episodes, problems = open_dataset(args.data)
    print(describe_dataset(args.data, episodes, problems))
    return 1 if problems else 0


def _run_close(args: argparse.Namespace) -> int:
    from fusionnav.data.episodes import close_unfinished

    closed = close_unfinished(args.data)
    for name, frames in closed.items():
        print(f"closed {name} with {frames} frames")
    print(f"{len(closed)} unfinished episode(s) closed in {args.data}")
    return 0


def _run_show(args: argparse.Namespace) -> int:
    from fusionnav.data.inspect import find_episode, open_dataset, write_contact_sheet, write_video

    suffix = args.out.suffix.lower()
    if suffix not in (".png", ".mp4"):
        raise UserError(f"--out {args.out} must end in .png (contact sheet) or .mp4 (video)")
    if args.frames < 1:
        raise UserError(f"--frames must be at least 1, not {args.frames}")
    episodes, _ = open_dataset(args.data)
    episode = find_episode(episodes, args.episode)
    if suffix == ".png":
        write_contact_sheet(episode, args.out, frames=args.frames)
    else:
        write_video(episode, args.out, fps=args.fps)
    print(f"wrote {args.out} ({episode.name}, {len(episode)} frames)")
    return 0


def _run_export_lerobot(args: argparse.Namespace) -> int:
    from fusionnav.data.lerobot import export_lerobot

    if args.fps is not None and args.fps < 1:
        raise UserError(f"--fps must be at least 1, not {args.fps}")
    summary = export_lerobot(args.data, args.out, fps=args.fps, task=args.task)
    print(f"wrote {args.out}: {summary.episodes} episodes, {summary.frames} frames ({summary.rate()})")
    return 0


def _run_import_lerobot(args: argparse.Namespace) -> int:
    from fusionnav.data.lerobot import import_lerobot

    if args.depth_scale_m is not None and not args.depth_scale_m > 0:
        raise UserError(f"--depth-scale-m must be a positive number of metres, not {args.depth_scale_m}")
    summary = import_lerobot(
        args.lerobot_dir,
        args.out,
        color_key=args.color_key,
        depth_key=args.depth_key,
        prefix=args.prefix,
        depth_scale_m=args.depth_scale_m,
    )
    print(f"imported {summary.episodes} episodes, {summary.frames} frames into {args.out} ({summary.rate()})")
    return 0
