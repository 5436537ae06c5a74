"""`fusionnav reproduce`: the paper's study end to end, with a report."""

from __future__ import annotations

from fusionnav.reproduce.profiles import PROFILES, resolve_profile
from fusionnav.train.cli import add_logger_flag


def register(subparsers, formatter_class) -> None:
    profiles = "\n".join(f"  {name}: {p.description}" for name, p in PROFILES.items())
    parser = subparsers.add_parser(
        "reproduce",
        formatter_class=formatter_class,
        help="run the paper's whole study in simulation, with a report",
        description="Record demonstrations, grid-search learning rates (Table 1), train the three nets (Fig. 7), "
        "evaluate them (Table 2), run the single-modality ablation (Table 3), run closed-loop trials "
        "with fused, color-only and depth-only input in known and unknown worlds (Fig. 8-10), train "
        "modality-dropout variants, time control latency, and write DIR/report.md. Rerunning with "
        f"the same --out skips finished stages.\n\nprofiles:\n{profiles}",
    )
    parser.add_argument("--profile", default="quick", choices=list(PROFILES), help="scale of the study")
    parser.add_argument("--out", default="reproduce-out", help="study directory")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="override a profile value, e.g. --set trials.per_cell=20 (see profiles.py); repeatable",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_logger_flag(parser)  # how the study runs, not what it trains: not a profile setting, free to change on a rerun
    parser.set_defaults(func=run)


def run(args) -> int:
    from fusionnav.reproduce.pipeline import run_study

    report = run_study(
        resolve_profile(args.profile, args.set), args.out, progress=not args.no_progress, logger=args.logger
    )
    print(report.read_text().split("\n## ")[0])
    return 0
