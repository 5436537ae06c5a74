"""A small learnable toy dataset: one box, seen in both modalities, decides the turn.

Used by tests and benchmarks so they never need the simulator. The box's horizontal centre x
(0 = left edge, 1 = right edge) sets the label: angular velocity = gain * (0.5 - x) rad/s, so a
box on the right means turn left (positive, counter-clockwise). Color and depth both show the
box, so either modality alone suffices and fusion is learnable.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fusionnav.data.episodes import CameraIntrinsics, EpisodeMeta, EpisodeWriter


def synthetic_frame(rng: np.random.Generator, height: int, width: int, gain_radps: float = 1.0):
    """One (color, depth_mm, angular_velocity) sample."""
    x = rng.uniform(0.15, 0.85)
    box_w = int(width * rng.uniform(0.18, 0.3))
    box_h = int(height * rng.uniform(0.35, 0.6))
    left = int(x * width - box_w / 2)
    top = height // 2 - box_h // 2
    color = np.empty((height, width, 3), dtype=np.uint8)
    color[:] = rng.integers(90, 140, size=3, dtype=np.uint8)
    color += rng.integers(0, 12, size=(height, width, 1), dtype=np.uint8)
    color[top:top + box_h, max(left, 0):left + box_w] = rng.integers(180, 255, size=3, dtype=np.uint8)
    depth = np.full((height, width), 4000, dtype=np.uint16)
    depth[top:top + box_h, max(left, 0):left + box_w] = int(rng.uniform(700, 1500))
    depth[rng.random((height, width)) < 0.02] = 0  # sensor holes
    angular_velocity = gain_radps * (0.5 - x) + rng.normal(0, 0.01)
    return color, depth, float(angular_velocity)


def write_synthetic_dataset(root: str | Path, episodes: int = 6, frames_per_episode: int = 40,
                            height: int = 45, width: int = 80, seed: int = 0,
                            random_labels: bool = False) -> Path:
    """Write a toy dataset; `random_labels` makes labels unrelated to images (nothing to learn)."""
    rng = np.random.default_rng(seed)
    meta = EpisodeMeta(source="synthetic", environment="toy boxes", family="synthetic",
                       color_shape=(height, width, 3), depth_shape=(height, width),
                       intrinsics=CameraIntrinsics.from_fov(width, height, 42.0))
    for e in range(episodes):
        with EpisodeWriter(root, f"toy-{e:03d}", meta) as writer:
            for f in range(frames_per_episode):
                color, depth, label = synthetic_frame(rng, height, width)
                if random_labels:
                    label = float(rng.normal(0, 0.3))
                writer.append(color, depth, label, 0.1, timestamp_s=f * 0.2)
    return Path(root)
