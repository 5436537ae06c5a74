"""A small learnable toy dataset: one box, seen in both modalities, decides the turn.

Used by tests and benchmarks so they never need the simulator. The box's horizontal centre x
(0 = left edge, 1 = right edge) sets the label: angular velocity = gain * (0.5 - x) rad/s, so a
box on the right means turn left (positive, counter-clockwise). Color and depth both show the
box, so either modality alone suffices and fusion is learnable. With `view_rays`, each frame
also stores SYNTHETIC_RAYS view rays: the box's distance where a ray's column meets the box, else
the background's 4 m (rays run right to left, as the simulator's do).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fusionnav.data.episodes import CameraIntrinsics, EpisodeMeta, EpisodeWriter

SYNTHETIC_RAYS = {"count": 9, "half_angle_deg": 21.0, "range_m": 6.0}


def synthetic_rays(depth_mm: np.ndarray) -> np.ndarray:
    """The SYNTHETIC_RAYS of a synthetic depth frame: its middle row's depth at each ray's column, metres."""
    height, width = depth_mm.shape
    columns = np.linspace(width - 1, 0, SYNTHETIC_RAYS["count"]).round().astype(int)  # right to left
    row = depth_mm[height // 2].astype(np.float32) / 1000.0
    return np.where(row[columns] > 0, row[columns], 4.0).astype(np.float32)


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
    color[top : top + box_h, max(left, 0) : left + box_w] = rng.integers(180, 255, size=3, dtype=np.uint8)
    depth = np.full((height, width), 4000, dtype=np.uint16)
    depth[top : top + box_h, max(left, 0) : left + box_w] = int(rng.uniform(700, 1500))
    depth[rng.random((height, width)) < 0.02] = 0  # sensor holes
    angular_velocity = gain_radps * (0.5 - x) + rng.normal(0, 0.01)
    return color, depth, float(angular_velocity)


def write_synthetic_dataset(
    root: str | Path,
    episodes: int = 6,
    frames_per_episode: int = 40,
    height: int = 45,
    width: int = 80,
    seed: int = 0,
    random_labels: bool = False,
    view_rays: bool = False,
) -> Path:
    """Write a toy dataset; `random_labels` makes labels unrelated to images (nothing to learn);
    `view_rays` stores each frame's `synthetic_rays`."""
    rng = np.random.default_rng(seed)
    meta = EpisodeMeta(
        source="synthetic",
        environment="toy boxes",
        family="synthetic",
        color_shape=(height, width, 3),
        depth_shape=(height, width),
        intrinsics=CameraIntrinsics.from_fov(width, height, 42.0),
        view_rays=dict(SYNTHETIC_RAYS) if view_rays else None,
    )
    for e in range(episodes):
        with EpisodeWriter(root, f"toy-{e:03d}", meta) as writer:
            for f in range(frames_per_episode):
                color, depth, label = synthetic_frame(rng, height, width)
                if random_labels:
                    label = float(rng.normal(0, 0.3))
                writer.append(
                    color,
                    depth,
                    label,
                    0.1,
                    timestamp_s=f * 0.2,
                    view_rays_m=synthetic_rays(depth) if view_rays else None,
                )
    return Path(root)
