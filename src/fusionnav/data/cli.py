"""`fusionnav data info|show` and `fusionnav import-bag`: check a dataset, and build one from bags."""

from __future__ import annotations

import argparse
from pathlib import Path

from fusionnav.errors import UserError
from fusionnav.ros.cli import add_pairing_arguments, topics_from_args

IMPORT_DESCRIPTION = """\
Turn ROS bags into episodes in DATA, one episode per bag, with the pairing rule of
'fusionnav ros record': each color image is matched to the depth image with the nearest
header stamp (within --slop) and labelled with the most recent command on the command
topic at most --max-command-age old; the rest are dropped and counted.

BAG is a ROS 1 .bag file, a ROS 2 bag directory (sqlite3 or mcap), or a .db3 / .mcap file.
No ROS install is needed (the rosbags library reads them all). Every bag is checked before
any is written, and an episode appears in DATA only once complete.

  fusionnav import-bag runs/*.bag --out data/lab
  fusionnav import-bag rosbag2_2024_05_01 --out data/lab --color-topic /camera/camera/color/image_raw
  fusionnav import-bag run.bag --out data/lab --dry-run     # report what the bag holds, write nothing
"""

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
    """Add `data` (info, show) and `import-bag`."""
    data = subparsers.add_parser(
        "data", help="inspect a dataset: summary, contact sheet, video", formatter_class=formatter_class,
        description="Inspect a dataset before training. See 'fusionnav data SUBCOMMAND --help'.")
    commands = data.add_subparsers(dest="data_command", metavar="SUBCOMMAND")
    commands.required = True

    info = commands.add_parser("info", help="episodes, frames, durations, sources, label histogram",
                               description=INFO_DESCRIPTION, formatter_class=formatter_class)
    info.add_argument("data", type=Path, metavar="DATA", help="dataset directory")
    info.set_defaults(func=_run_info)

    show = commands.add_parser("show", help="contact sheet PNG or MP4 of one episode",
                               description=SHOW_DESCRIPTION, formatter_class=formatter_class)
    show.add_argument("data", type=Path, metavar="DATA", help="dataset directory")
    show.add_argument("--episode", default="0", metavar="K", help="episode number (from 'data info') or name")
    show.add_argument("--out", required=True, type=Path, metavar="FILE", help="a .png contact sheet or an .mp4 video")
    show.add_argument("--frames", type=int, default=12, metavar="N", help="frames on the contact sheet")
    show.add_argument("--fps", type=float, default=None, help="video frame rate; default: the episode's own")
    show.set_defaults(func=_run_show)

    bags = subparsers.add_parser("import-bag", help="ROS 1 / ROS 2 bags -> episodes", description=IMPORT_DESCRIPTION,
                                 formatter_class=formatter_class)
    bags.add_argument("bags", nargs="+", type=Path, metavar="BAG", help="bag files or ROS 2 bag directories")
    bags.add_argument("--out", required=True, type=Path, metavar="DATA",
                      help="dataset directory (created if new; an existing fusionnav dataset gains episodes)")
    bags.add_argument("--prefix", default="", help="put this before each episode name (the bag's name)")
    bags.add_argument("--environment", default=None, help="free text stored with each episode; default: the bag's name")
    bags.add_argument("--family", default="real", help="environment family stored with each episode")
    bags.add_argument("--dry-run", action="store_true", help="check the bags and report what they hold; write nothing")
    add_pairing_arguments(bags)
    bags.set_defaults(func=_run_import)


def _run_info(args: argparse.Namespace) -> int:
    from fusionnav.data.inspect import describe_dataset, open_dataset

    episodes, problems = open_dataset(args.data)
    print(describe_dataset(args.data, episodes, problems))
    return 1 if problems else 0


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


def _run_import(args: argparse.Namespace) -> int:
    from fusionnav.data.bags import ImportOptions, import_bags, scan_bag

    options = ImportOptions(topics=topics_from_args(args), max_command_age_s=args.max_command_age,
                            slop_s=args.slop, environment=args.environment, family=args.family)
    if args.dry_run:
        for bag in args.bags:
            print(scan_bag(bag, options).describe())
        return 0
    results = import_bags(args.bags, args.out, options, prefix=args.prefix,
                          on_scanned=lambda scan: print(f"checked {scan.describe()}"))
    for scan, name, counts in results:
        print(f"{scan.path} -> episode {name}: {counts.describe(options.max_command_age_s)}")
    total = sum(counts.written for _, _, counts in results)
    print(f"imported {len(results)} bags, {total} frames into {args.out}")
    return 0
