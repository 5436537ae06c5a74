"""The export's parity check: real frames, and how far an exported graph's output is from torch's on them."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from fusionnav import checks
from fusionnav.errors import UserError

Frame = tuple[np.ndarray, np.ndarray, float]  # color (H, W, 3) uint8, depth (H, W) uint16, depth_scale_m


def parity_frames(run_config, data_dir: str | Path | None, count: int) -> list[Frame]:
    """Up to `count` frames spread over the test episodes of `run_config` (a RunConfig, or None), or over
    any episodes of `data_dir`."""
    from fusionnav.data.episodes import list_episodes

    data = run_config.data if run_config else None
    root = checks.dataset_of_run(data_dir, data.root if data else None, "the parity check")
    episodes = list_episodes(root)
    test_names = set(data.episodes("test")) if data and data_dir is None else set()
    chosen = [e for e in episodes if e.name in test_names] or episodes
    index = [(e, i) for e in chosen for i in range(len(e))]
    picks = np.linspace(0, len(index) - 1, num=min(count, len(index))).round().astype(int)
    frames = [
        (
            np.array(index[p][0].color[index[p][1]]),
            np.array(index[p][0].depth[index[p][1]]),
            index[p][0].meta.depth_scale_m,
        )
        for p in picks
    ]
    shapes = {f[0].shape for f in frames}
    if len(shapes) > 1:
        raise UserError(
            f"the parity frames come in several sizes {sorted(shapes)}; pass --data with one camera's episodes"
        )
    return frames


def max_abs_error_radps(policy, frames: list[Frame], expected_radps: np.ndarray, which: Iterable[int]) -> float:
    """Max |policy(frame) - expected| over the frames numbered `which`, rad/s."""
    return float(max(abs(policy(*frames[i]) - expected_radps[i]) for i in which))
