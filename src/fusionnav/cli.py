"""The `fusionnav` command: a thin layer that parses options and calls library functions.

Each area of the package registers its own subcommands through a `register(subparsers)`
function in its `cli` module; this file only wires them and turns expected errors into one
clear line and a non-zero exit.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

from fusionnav import __version__
from fusionnav.checks import one_line, os_error_line
from fusionnav.errors import UserError
from fusionnav.reporting import report_on_stdout

# Modules whose register(subparsers) adds subcommands, in --help order.
COMMAND_MODULES = [
    "fusionnav.sim.cli",  # sim record, sim show, navigate
    "fusionnav.train.cli",  # models, lr-search, train, ablate
    "fusionnav.evaluate.cli",  # evaluate, saliency
    "fusionnav.data.cli",  # import-lerobot, data info, data show, data export-lerobot
    "fusionnav.ros.cli",  # import-bag, ros record, ros node, ros2 record, ros2 node
    "fusionnav.robot.cli",  # drive
    "fusionnav.export.cli",  # export
    "fusionnav.reproduce.cli",  # reproduce
]

# The extra that installs each optional third-party module (pyproject.toml's optional-dependencies):
# a command that needs one that is missing says which extra to install.
EXTRA_OF_MODULE = {
    "torch": "train",
    "lightning": "train",
    "safetensors": "train",
    "sklearn": "train",
    "matplotlib": "train",
    "mujoco": "sim",
    "scipy": "sim",
    "onnx": "deploy",
    "onnxscript": "deploy",
    "onnxruntime": "runtime",
    "serial": "runtime",
    "rosbags": "bags",
    "imageio_ffmpeg": "bags",
    "pyarrow": "lerobot",
    "av": "lerobot",
    "PIL": "lerobot",
    "tensorboard": "logs",
}


def readable_default(value) -> str:
    """An option's default as a user would type it: sequences space-separated (`45 80`), dicts as JSON."""
    if isinstance(value, (tuple, list)):
        return " ".join(str(item) for item in value)
    if isinstance(value, dict):
        return json.dumps(value)
    return str(value)


class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Shows each option's default, 0 included, in readable form, except where there is none (None, '', [],
    an on/off flag) or the help already says it; keeps descriptions' line breaks."""

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        no_default = default is None or default is argparse.SUPPRESS or default in ("", [], ())
        if action.required or no_default or action.nargs == 0 or not action.option_strings or "default" in text:
            return text
        return f"{text} (default: {readable_default(default).replace('%', '%%')})"


class _Parser(argparse.ArgumentParser):
    """An option error is one line, like every other expected error (`--help` shows the usage)."""

    def error(self, message: str):
        command = self.prog.removeprefix("fusionnav").strip()
        self.exit(2, f"fusionnav: error: {command + ': ' if command else ''}{one_line(message)}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="fusionnav",
        description="Record RGB-D demonstrations, train the paper's fusion CNNs, evaluate and deploy them.",
        formatter_class=_HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"fusionnav {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers.required = True
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as err:
            if not (name == err.name or name.startswith(f"{err.name}.")):  # a dependency is missing
                raise
            continue
        module.register(subparsers, _HelpFormatter)
    return parser


def split_ros_arguments(argv: list[str]) -> tuple[list[str], list[str]]:
    """(our arguments, ROS arguments). ROS 1: roslaunch and rosrun add `__name:=NAME`, `__log:=PATH` and
    remappings such as `/cmd_vel:=/base/cmd_vel`; ROS 2: everything from `--ros-args` up to `--` or the end."""
    if "--ros-args" in argv:
        start = argv.index("--ros-args")
        end = argv.index("--", start) if "--" in argv[start:] else len(argv)
        ours, ros = [*argv[:start], *argv[end + 1 :]], argv[start:end]
        return ours, ros
    ros = [a for a in argv if ":=" in a and not a.startswith("-")]
    return [a for a in argv if a not in ros], ros


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv, ros_arguments = split_ros_arguments(sys.argv[1:] if argv is None else list(argv))
    args = parser.parse_args(argv)
    if ros_arguments and not getattr(args, "takes_ros_arguments", False):
        parser.error(
            f"ROS arguments ({' '.join(ros_arguments)}) only apply to 'fusionnav ros node', 'ros record', "
            "'ros2 node' and 'ros2 record'"
        )
    if ros_arguments and getattr(args, "takes_ros_arguments", 0) != (2 if ros_arguments[0] == "--ros-args" else 1):
        parser.error(
            f"'{args.command}' takes ROS {args.takes_ros_arguments}'s arguments, not {' '.join(ros_arguments)}; "
            + (
                "ROS 2 wants --ros-args -r FROM:=TO -p NAME:=VALUE"
                if args.takes_ros_arguments == 2
                else "ROS 1 wants FROM:=TO"
            )
        )
    args.ros_arguments = ros_arguments
    report_on_stdout()
    try:
        result = args.func(args)
    except UserError as err:
        print(f"fusionnav: error: {one_line(err)}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return 0
    except OSError as err:  # disk full, permission denied, read-only: one line naming the path
        if err.errno is None:
            raise
        print(f"fusionnav: error: {os_error_line(err)}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as err:
        missing = (err.name or "").split(".")[0]
        if missing not in EXTRA_OF_MODULE:
            raise
        print(
            f"fusionnav: error: '{args.command}' needs {missing}, which is not installed; "
            f"pip install 'fusionnav[{EXTRA_OF_MODULE[missing]}]'",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print("fusionnav: interrupted", file=sys.stderr)
        return 130
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
