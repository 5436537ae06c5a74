"""Checks at the edge, in one place: numbers, sizes, files and output directories that commands take.

Each check raises `UserError` with one line that names the setting and what it takes, so every
command refuses a bad input before it starts work. Torch-free and simulator-free.
"""

from __future__ import annotations

import errno
import json
import math
import os
import stat
from collections.abc import Sequence
from pathlib import Path

from fusionnav.errors import UserError

DATASET_MARKER = "dataset.json"  # the file that makes a directory a fusionnav dataset (`fusionnav.data.episodes`)


def number(
    value,
    name: str,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    integer: bool = False,
) -> float | int:
    """`value` as a finite number (an int with `integer`) within [low, high] (open ends with `*_open`)."""
    kind = "a whole number" if integer else "a finite number"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (integer and not float(value).is_integer()):
        raise UserError(f"{name} must be {kind}{_range_text(low, high, low_open, high_open)}, got {value!r}")
    if not math.isfinite(value):
        raise UserError(f"{name} must be {kind}{_range_text(low, high, low_open, high_open)}, got {value}")
    too_low = low is not None and (value <= low if low_open else value < low)
    too_high = high is not None and (value >= high if high_open else value > high)
    if too_low or too_high:
        raise UserError(f"{name} must be {kind}{_range_text(low, high, low_open, high_open)}, got {value:g}")
    return int(value) if integer else float(value)


def _range_text(low, high, low_open: bool, high_open: bool) -> str:
    if low is not None and high is not None:
        return f" in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    if low is not None:
        return f" {'>' if low_open else '>='} {low:g}"
    if high is not None:
        return f" {'<' if high_open else '<='} {high:g}"
    return ""


def count(value, name: str, minimum: int = 1) -> int:
    """A whole number >= `minimum` (how many of something)."""
    return number(value, name, low=minimum, integer=True)


def turn_classes(rates, name: str = "the turn classes") -> tuple[float, ...]:
    """() for a net's regression output, else at least two finite, increasing rates in rad/s."""
    if isinstance(rates, (str, bytes)) or not hasattr(rates, "__len__"):
        raise UserError(f"{name} must be a list of rates in rad/s, got {rates!r}")
    rates = tuple(number(rate, f"every rate of {name}") for rate in rates)
    if len(rates) == 1 or any(b <= a for a, b in zip(rates, rates[1:])):
        raise UserError(f"{name} must be empty or at least two increasing rates in rad/s, got {list(rates)}")
    return rates


def sizes(value, name: str, length: int | None = None) -> tuple[int, ...]:
    """A list of positive whole numbers (`length` of them when given), e.g. an image's (H, W)."""
    wanted = f"{length} " if length else ""
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or (length and len(value) != length):
        raise UserError(f"{name} must be a list of {wanted}whole numbers >= 1, got {value!r}")
    if not value or any(isinstance(v, bool) or not isinstance(v, int) or v < 1 for v in value):
        raise UserError(f"{name} must be a list of {wanted}whole numbers >= 1, got {list(value)!r}")
    return tuple(value)


def choice(value, name: str, choices: Sequence[str]) -> str:
    if value not in choices:
        raise UserError(f"{name} must be one of {', '.join(choices)}, got {value!r}")
    return value


def regular_file(path: str | Path, what: str = "file") -> Path:
    """`path` when it is a regular file; a FIFO, device, socket or directory is refused, never opened."""
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise UserError(f"{what} {path} does not exist") from None
    except OSError as err:
        raise UserError(os_error_line(err, path)) from None
    if stat.S_ISDIR(mode):
        raise UserError(f"{what} {path} is a directory; it must be a regular file")
    if not stat.S_ISREG(mode):
        raise UserError(f"{what} {path} is not a regular file (a FIFO, socket or device); refusing to read it")
    return path


def read_text(path: str | Path, what: str = "file") -> str:
    """The text of a regular file; one UserError line when it is missing, special or unreadable."""
    path = regular_file(path, what)
    try:
        return path.read_text()
    except UnicodeDecodeError:
        raise UserError(f"{what} {path} is not text; is it the right file?") from None
    except OSError as err:
        raise UserError(os_error_line(err, path)) from None


def read_json(path: str | Path, what: str = "file", expect: type = dict):
    """The JSON value of a regular file, which must be an `expect` (a JSON object by default)."""
    path = Path(path)
    try:
        value = json.loads(read_text(path, what))
    except json.JSONDecodeError as err:
        raise UserError(f"{what} {path} is not valid JSON ({err}); delete it or restore it") from None
    if not isinstance(value, expect):
        kind = {dict: "object", list: "list"}.get(expect, expect.__name__)
        raise UserError(f"{what} {path} must hold a JSON {kind}, not {type(value).__name__}; delete it or restore it")
    return value


def dataset_of_run(data_dir: str | Path | None, run_dataset: str | None, purpose: str) -> Path:
    """The dataset a command reads: `--data` when given, else the one the run was trained on (`run_dataset`,
    from its config.json), which must still be at hand."""
    if data_dir is not None:
        return Path(data_dir)
    if not run_dataset or not Path(run_dataset).is_dir():
        where = f" ({run_dataset})" if run_dataset else ""
        raise UserError(f"{purpose} needs the run's dataset{where}, which is not at hand; pass --data DATA")
    return Path(run_dataset)


def output_directory(path: str | Path, what: str = "--out", inputs: Sequence[str | Path] = ()) -> Path:
    """An output directory that may be made or added to: not a file, not inside a dataset (unless it is
    that dataset), and neither inside nor around any of `inputs`."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UserError(f"{what} {path} exists and is not a directory; choose a directory")
    resolved = path.resolve()
    for parent in resolved.parents:
        if (parent / DATASET_MARKER).is_file():
            raise UserError(f"{what} {path} lies inside the dataset {parent}; choose a directory outside it")
    for source in inputs:
        source = Path(source).resolve()
        if resolved == source or source in resolved.parents or resolved in source.parents:
            raise UserError(f"{what} {path} overlaps the input {source}; choose a directory outside it")
    return path


def os_error_line(err: OSError, path: str | Path | None = None) -> str:
    """One line for a failed file operation, naming the path: disk full, permission, read-only, ..."""
    where = path or err.filename or "a file"
    if err.errno == errno.ENOSPC:
        return f"no space left on the device while writing {where}; free some space and rerun"
    if err.errno in (errno.EACCES, errno.EPERM):
        return f"permission denied: {where}; check its owner and mode"
    if err.errno == errno.EROFS:
        return f"{where} is on a read-only file system; choose another location"
    return f"{where}: {err.strerror or err}"


def one_line(text: str) -> str:
    """An error message as one line. A worker process's error re-raised by torch's DataLoader carries
    the worker's traceback; its last line holds the original message."""
    lines = [line.strip() for line in str(text).splitlines() if line.strip()]
    if not lines:
        return "unknown error"
    if len(lines) > 1 and any(line.startswith("Original Traceback") for line in lines):
        last = lines[-1]
        prefix, sep, message = last.partition(": ")
        return message if sep and "." in prefix and " " not in prefix else last
    return "; ".join(lines)
