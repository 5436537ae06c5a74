"""`fusionnav evaluate`: the paper's Table 2 metrics of one or more runs on their test split."""

from __future__ import annotations

from pathlib import Path



def register(subparsers, formatter_class) -> None:
    parser = subparsers.add_parser(
        "evaluate", formatter_class=formatter_class, help="MAE, RMSE, MedAE and Variance Score on the test split",
        description="Evaluate finished runs on the test split recorded in each run (episodes never seen in "
                    "training). Writes RUN/metrics.{json,md} per run, and with several runs a combined Table 2 "
                    "to --out. --modality zeroes an input at evaluation time to simulate a failed sensor.")
    parser.add_argument("runs", nargs="+", metavar="RUN", help="run directories made by 'fusionnav train'")
    parser.add_argument("--data", required=True, help="the dataset the runs were trained on")
    parser.add_argument("--split", default="test", choices=["train", "val", "test"])
    parser.add_argument("--modality", choices=["fused", "color", "depth"], default=None,
                        help="inputs at evaluation time (default: what each run was trained on)")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--out", default=None, help="directory for the combined table2.{json,md}")
    parser.add_argument("--no-progress", action="store_true")
    parser.set_defaults(func=run)


def run(args) -> int:
    from fusionnav.evaluate.metrics import evaluate_run, table2_markdown, write_table

    rows = [evaluate_run(run_dir, args.data, args.split, args.modality, args.batch_size, not args.no_progress)
            for run_dir in args.runs]
    table = table2_markdown(rows)
    if args.out:
        write_table(rows, Path(args.out), "table2", table)
    print(table)
    return 0
