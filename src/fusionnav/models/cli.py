"""`fusionnav models`: the three nets, their input shapes and trainable parameter counts."""

from __future__ import annotations

from fusionnav.models import MODELS, build_model, count_trainable_parameters, make_config


def register(subparsers, formatter_class) -> None:
    parser = subparsers.add_parser(
        "models", help="list the networks with input shapes and parameter counts",
        description="List NetEmb, NetConEmb and NetGated at the reference sizes (DESIGN.md section 3) "
                    "or at another input size.", formatter_class=formatter_class)
    parser.add_argument("--input-hw", type=int, nargs=2, default=(90, 160), metavar=("H", "W"),
                        help="input height and width in pixels")
    parser.set_defaults(func=run)


def run(args) -> int:
    height, width = args.input_hw
    print(f"{'model':<10} {'color input':<12} {'depth input':<12} {'trainable parameters':>21}  fusion")
    for name, spec in MODELS.items():
        model = build_model(make_config(name, input_hw=(height, width)))
        print(f"{name:<10} {f'3x{height}x{width}':<12} {f'1x{height}x{width}':<12} "
              f"{count_trainable_parameters(model):>21,}  {spec.summary}")
    return 0
