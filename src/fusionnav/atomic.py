"""Atomic writes, in one place: a reader sees the old file (or directory) or the new one, never half of one.

Everything is written beside its target under a temporary name and renamed over it (`os.replace`)
only once complete; on an error the temporary is removed and the target left as it was.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: str | Path, temporary_name: str | None = None) -> Iterator[Path]:
    """Yields the temporary path to write (`NAME.tmp` beside `path`, or `temporary_name` for a writer
    that needs a particular suffix); renames it to `path` when the block ends without an error."""
    path = Path(path)
    tmp = path.with_name(temporary_name or path.name + ".tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as err:
        if err.filename is None and err.errno is not None:  # a failed write() names no file; say which
            raise OSError(err.errno, err.strerror, str(path)) from err
        raise
    finally:
        if tmp.is_dir() and not tmp.is_symlink():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp.unlink(missing_ok=True)


def write_text_atomic(path: str | Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json_atomic(path: str | Path, payload, indent: int = 2) -> None:
    write_text_atomic(path, json.dumps(payload, indent=indent) + "\n")
