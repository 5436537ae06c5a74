"""`fusionnav evaluate`: the paper's Table 2 metrics of one or more runs on their test split."""

from __future__ import annotations

from pathlib import Path

from fusionnav import checks
from fusionnav.modalities import MODALITIES


def register(subparsers, formatter_class) -> None:
    parser = subparsers.add_parser(
        "evaluate",
        formatter_class=formatter_class,
        help="MAE, RMSE, MedAE and Variance Score on the test split",
        description="Evaluate finished runs on the test split recorded in each run (episodes never seen in "
        "training). Writes RUN/metrics.{json,md} per run, and with several runs a combined Table 2 "
        "to --out. --modality zeroes an input at evaluation time to simulate a failed sensor.",
    )
    parser.add_argument("runs", nargs="+", metavar="RUN", help="run directories made by 'fusionnav train'")
    parser.add_argument("--data", default=None, help="the dataset (default: the one each run was trained on)")
    parser.add_argument(
        "--split", default="test", choices=["train", "val", "test"], help="which of the run's episode splits"
    )
    parser.add_argument(
        "--modality",
        choices=MODALITIES,
        default=None,
        help="inputs at evaluation time (default: what each run was trained on)",
    )
    parser.add_argument("--batch-size", type=int, default=64, help="frames per forward pass")
    parser.add_argument("--out", default=None, help="directory for the combined table2.{json,md}")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)

    saliency = subparsers.add_parser(
        "saliency",
        formatter_class=formatter_class,
        help="where a net looks: per-modality saliency maps",
        description="For frames spread over a run's test split, the |gradient x input| attribution of the "
        "predicted angular velocity to every color and depth pixel, drawn beside the images "
        "(OUT/saliency.png), and each frame's color share of the total attribution "
        "(OUT/saliency.json): near 100 %% the net steers by color, near 0 %% by depth.\n\n"
        "example:\n  fusionnav saliency runs/netemb --out figures/netemb-saliency",
    )
    saliency.add_argument("run", metavar="RUN", help="a run directory made by 'fusionnav train'")
    saliency.add_argument("--out", required=True, help="directory for saliency.png and saliency.json")
    saliency.add_argument("--data", default=None, help="the dataset (default: the one the run was trained on)")
    saliency.add_argument("--frames", type=int, default=6, help="frames, evenly spread over the test split")
    saliency.add_argument(
        "--modality",
        choices=MODALITIES,
        default=None,
        help="inputs (default: what the run was trained on)",
    )
    saliency.set_defaults(func=run_saliency)


def run(args) -> int:
    from fusionnav.evaluate.metrics import evaluate_run, table2_markdown, write_table

    checks.count(args.batch_size, "--batch-size")
    if args.out:
        checks.output_directory(args.out)

    rows = [
        evaluate_run(run_dir, args.data, args.split, args.modality, args.batch_size, not args.no_progress)
        for run_dir in args.runs
    ]
    table = table2_markdown(rows)
    if args.out:
        write_table(rows, Path(args.out), "table2", table)
    print(table)
    return 0


def run_saliency(args) -> int:
    from fusionnav.evaluate.saliency import describe, saliency_report

    checks.count(args.frames, "--frames")
    checks.output_directory(args.out)

    summary = saliency_report(args.run, args.out, args.data, args.frames, args.modality)
    print(
        f"wrote {Path(args.out) / 'saliency.png'} and saliency.json ({len(summary['frames'])} frames): "
        f"{describe(summary)}"
    )
    return 0
