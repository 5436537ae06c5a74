"""`fusionnav export RUN`: a trained run -> an ONNX file that passed the parity check."""

from __future__ import annotations

from pathlib import Path

from fusionnav import checks
from fusionnav.errors import UserError


def register(subparsers, formatter_class) -> None:
    export = subparsers.add_parser(
        "export",
        help="export a trained run to ONNX and check it against torch",
        description="Export RUN's net to ONNX (with preprocessing inside the graph when the frame size allows) "
        "and verify it against torch on real frames of a dataset; the file is written only if every "
        "output is within the tolerance.",
        formatter_class=formatter_class,
    )
    export.add_argument("run", metavar="RUN", help="run directory")
    export.add_argument(
        "--onnx", action="store_true", help="export to ONNX: the only format and what export does without it"
    )
    export.add_argument("--out", metavar="FILE", help="output file; none: RUN/model.onnx")
    export.add_argument(
        "--data",
        metavar="DATA",
        help="dataset for the parity frames; none: the test split of the dataset the run was trained on",
    )
    export.add_argument("--frames", type=int, default=16, help="how many dataset frames to check")
    export.add_argument("--no-quantize", action="store_true", help="keep float32 weights in every layer")
    export.add_argument("--tolerance", type=float, default=1e-3, help="largest allowed |onnx - torch|, rad/s")
    export.set_defaults(func=run_export)


def run_export(args) -> int:
    from fusionnav.export.onnx_export import export_onnx

    checks.count(args.frames, "--frames")
    checks.number(args.tolerance, "--tolerance", low=0, low_open=True)
    if args.out:
        out = Path(args.out)
        if out.is_dir() or not out.parent.is_dir():
            raise UserError(f"--out {out} must name a file in an existing directory")
    report = export_onnx(
        args.run,
        out_path=args.out,
        data_dir=args.data,
        frames=args.frames,
        quantize=not args.no_quantize,
        tolerance_radps=args.tolerance,
    )
    print(report.format())
    return 0
