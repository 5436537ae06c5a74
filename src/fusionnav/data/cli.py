"""`fusionnav data info|show|close`: check a dataset (`fusionnav import-bag`, which builds one from bags, is in fusionnav.ros.cli)."""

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


def register(subparsers, formatter_class) -> None:
    """Add `data` (info, close, show)."""
    data = subparsers.add_parser(
        "data",
        help="inspect a dataset: summary, contact sheet, video",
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
