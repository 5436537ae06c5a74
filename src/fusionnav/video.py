"""MP4 (H.264) files written frame by frame; needs the imageio-ffmpeg package."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from fusionnav.atomic import atomic_path
from fusionnav.errors import UserError


def check_mp4_writer() -> None:
    """Raise UserError when MP4s cannot be written here (call it before the work that makes the frames)."""
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        raise UserError("writing an MP4 needs the imageio-ffmpeg package: pip install imageio-ffmpeg") from None


@contextlib.contextmanager
def mp4_writer(out_path: str | Path, size_px: tuple[int, int], fps: float) -> Iterator[Callable[[np.ndarray], None]]:
    """Yields `send(frame)` for (H, W, 3) uint8 RGB frames of `size_px` = (W, H), both multiples of 16
    (H.264 macroblocks). The file appears under its name only once it is complete."""
    check_mp4_writer()
    import imageio_ffmpeg

    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(
        out_path, f"{out_path.stem}.partial{out_path.suffix}"
    ) as partial:  # ffmpeg picks the container by suffix
        writer = imageio_ffmpeg.write_frames(
            str(partial), size_px, fps=fps, codec="libx264", pix_fmt_out="yuv420p", macro_block_size=16, quality=7
        )
        writer.send(None)
        try:
            yield lambda frame: writer.send(np.ascontiguousarray(frame))
        finally:
            writer.close()
