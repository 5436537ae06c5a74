"""What every figure draws the same way: depth images in one colormap, with no reading in black
(`data show`'s contact sheets and videos, `sim show`, the failure videos of `navigate --video`)."""

from __future__ import annotations

DEPTH_COLORMAP = "turbo"


def depth_colormap():
    """The matplotlib colormap for depth in metres; masked pixels (no reading) come out black."""
    import matplotlib

    return matplotlib.colormaps[DEPTH_COLORMAP].with_extremes(bad="black")
