"""argparse pieces that several commands share: an option's old spelling, kept working after a rename.

    deprecated_alias(parser, "--command-topic", "--cmd-vel-topic", dest="cmd_vel_topic")

adds `--command-topic`, hidden from --help, that sets what `--cmd-vel-topic` sets and says so on stderr:
    fusionnav: warning: --command-topic is deprecated; use --cmd-vel-topic
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable


class _DeprecatedAlias(argparse.Action):
    def __init__(self, option_strings, dest, new: str, update: Callable | None = None, **kwargs):
        super().__init__(option_strings, dest, default=argparse.SUPPRESS, help=argparse.SUPPRESS, **kwargs)
        self.new = new
        self.update = update

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"fusionnav: warning: {option_string} is deprecated; use {self.new}", file=sys.stderr)
        if self.update is not None:
            values = self.update(getattr(namespace, self.dest), values)
        setattr(namespace, self.dest, values)


def deprecated_alias(parser, old: str, new: str, dest: str, update: Callable | None = None, **kwargs) -> None:
    """Add `old`, the former spelling of `new`, to `parser` (or an argument group): hidden from --help, it sets
    `dest` like `new` does and prints one deprecation line on stderr. `update(current, value)` makes the new
    option's value from the old one's where the old one set only part of it (`--width` of `--camera-hw H W`);
    `kwargs` (type, nargs, metavar) parse the old option's value as before."""
    parser.add_argument(old, dest=dest, action=_DeprecatedAlias, new=new, update=update, **kwargs)


def add_camera_hw(parser, default: tuple[int, int], help_text: str) -> None:
    """`--camera-hw H W`, the camera frame's size in pixels, in the order of `--input-hw H W` (the net's input)."""
    parser.add_argument("--camera-hw", type=int, nargs=2, default=default, metavar=("H", "W"), help=help_text)
