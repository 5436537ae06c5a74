"""The training dataset: frames of some episodes, preprocessed, with modality masking.

Splits are by episode (no episode gives frames to two splits) and reproducible from a seed.
Frames are read from the episodes' memory maps on demand, so a data set larger than RAM trains;
each DataLoader worker opens its own maps.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from fusionnav.data.episodes import DatasetError, Episode, list_episodes
from fusionnav.data.transforms import (
    InputConfig,
    apply_modality,
    check_modality,
    color_gains,
    color_orders,
    jitter_color,
    preprocess,
    reorder_color,
)

SPLITS = ("train", "val", "test")


def split_episodes(
    episode_names: list[str], seed: int = 0, val_fraction: float = 0.15, test_fraction: float = 0.15
) -> dict[str, list[str]]:
    """Shuffle episode names with `seed` and cut them into train/val/test (each non-empty)."""
    names = sorted(episode_names)
    if len(names) < 3:
        raise DatasetError(
            f"the dataset has {len(names)} episode(s); a train/val/test split by episode needs at least 3"
        )
    if not (0 < val_fraction < 1 and 0 < test_fraction < 1 and val_fraction + test_fraction < 1):
        raise DatasetError("val and test fractions must each be in (0, 1) and sum to less than 1")
    order = np.random.default_rng(seed).permutation(len(names))
    shuffled = [names[i] for i in order]
    n_test = max(1, round(test_fraction * len(names)))
    n_val = max(1, round(val_fraction * len(names)))
    n_val = min(n_val, len(names) - n_test - 1)
    return {
        "test": sorted(shuffled[:n_test]),
        "val": sorted(shuffled[n_test : n_test + n_val]),
        "train": sorted(shuffled[n_test + n_val :]),
    }


class FrameDataset(Dataset):
    """(color (3,h,w), depth (1,h,w), angular velocity) samples from the named episodes.

    `modality` masks an input for every sample; `modality_dropout` is the probability that a
    sample has one modality (chosen at random) zeroed, for robustness to a failed sensor;
    `mirror_probability` is the probability that a sample is mirrored left-right with its angular
    velocity negated (a left turn past a mirrored obstacle is the right turn past the original);
    `color_jitter` > 0 scales each sample's color by random brightness and per-channel gains
    (`fusionnav.data.transforms.color_gains`), so that a net does not learn the recordings' lighting.

    With `view_rays`, each sample also holds its frame's view rays (R,) as a fraction of their
    range (an auxiliary training target, `fusionnav.data.episodes`), reversed when mirrored;
    every episode must then have them, with the same rays.
    """

    def __init__(
        self,
        root: str | Path,
        episode_names: list[str],
        input_config: InputConfig,
        modality: str = "fused",
        modality_dropout: float = 0.0,
        mirror_probability: float = 0.0,
        view_rays: bool = False,
        color_jitter: float = 0.0,
        color_shuffle: float = 0.0,
    ):
        self.root = Path(root)
        self.episode_names = list(episode_names)
        self.input_config = input_config
        self.modality = check_modality(modality)
        if not 0.0 <= modality_dropout < 1.0:
            raise DatasetError(f"modality dropout must be in [0, 1), got {modality_dropout}")
        self.modality_dropout = modality_dropout
        if not 0.0 <= mirror_probability <= 1.0:
            raise DatasetError(f"mirror probability must be in [0, 1], got {mirror_probability}")
        self.mirror_probability = mirror_probability
        if not 0.0 <= color_jitter < 1.0:
            raise DatasetError(f"color jitter must be in [0, 1), got {color_jitter}")
        self.color_jitter = color_jitter
        if not 0.0 <= color_shuffle <= 1.0:
            raise DatasetError(f"color shuffle probability must be in [0, 1], got {color_shuffle}")
        self.color_shuffle = color_shuffle
        episodes = self._open()
        lengths = [len(e) for e in episodes]
        if sum(lengths) == 0:
            raise DatasetError(f"episodes {', '.join(self.episode_names)} hold no frames")
        self._lengths = lengths
        self._episode_index = np.repeat(np.arange(len(episodes)), lengths)
        self._frame_index = np.concatenate([np.arange(n) for n in lengths])
        self.angular_velocity_radps = np.concatenate([e.angular_velocity_radps for e in episodes]).astype(np.float32)
        self.view_rays = _view_ray_fractions(episodes) if view_rays else None  # (N, R) float32 in [0, 1]
        self._episodes: list[Episode] | None = None  # opened lazily in each worker process

    def _open(self) -> list[Episode]:
        if not (self.root / "dataset.json").is_file():
            raise DatasetError(f"dataset {self.root} does not exist or is not a fusionnav dataset")
        missing = [n for n in self.episode_names if not (self.root / "episodes" / n).is_dir()]
        if missing:
            raise DatasetError(
                f"dataset {self.root} lacks episode(s) {', '.join(missing[:5])} named by the split; "
                "is this the dataset the run was trained on?"
            )
        return [Episode(self.root / "episodes" / n) for n in self.episode_names]

    def __len__(self) -> int:
        return len(self._frame_index)

    def episodes(self) -> list[Episode]:
        """The dataset's episodes in index order, opened once per process."""
        if self._episodes is None:
            self._episodes = self._open()
        return self._episodes

    def raw_frame(self, index: int) -> tuple[np.ndarray, np.ndarray, float]:
        """Frame `index` as the sensor delivered it: color (H,W,3) uint8, depth (H,W) uint16, depth scale."""
        episode = self.episodes()[self._episode_index[index]]
        frame = self._frame_index[index]
        return episode.color[frame], episode.depth[frame], episode.meta.depth_scale_m

    def __getitem__(self, index: int):
        color, depth, depth_scale_m = self.raw_frame(index)
        color_t, depth_t = preprocess(color, depth, depth_scale_m, self.input_config, self.modality)
        angular_velocity = torch.tensor(self.angular_velocity_radps[index])
        if self.modality_dropout and torch.rand(()) < self.modality_dropout:
            color_t, depth_t = apply_modality(color_t, depth_t, "color" if torch.rand(()) < 0.5 else "depth")
        rays = torch.from_numpy(self.view_rays[index]) if self.view_rays is not None else None
        if self.mirror_probability and torch.rand(()) < self.mirror_probability:
            color_t, depth_t, angular_velocity = color_t.flip(-1), depth_t.flip(-1), -angular_velocity
            rays = rays.flip(-1) if rays is not None else None
        if self.color_jitter:
            color_t = jitter_color(color_t, color_gains(1, self.color_jitter)[0])
        if self.color_shuffle:
            color_t = reorder_color(color_t, color_orders(1, self.color_shuffle)[0])
        return (color_t, depth_t, angular_velocity) if rays is None else (color_t, depth_t, angular_velocity, rays)


def _view_ray_fractions(episodes: list[Episode]) -> np.ndarray:
    """Every frame's view rays as a fraction of their range, (N, R) float32; all episodes must share one ray set."""
    lacking = [e.name for e in episodes if e.view_rays_m is None]
    if lacking:
        raise DatasetError(
            f"{len(lacking)} episode(s) have no view rays (e.g. {lacking[0]}): the view-ray target needs "
            "episodes recorded in the simulator by this version ('fusionnav sim record')"
        )
    ray_sets = {tuple(sorted(e.meta.view_rays.items())) for e in episodes}
    if len(ray_sets) > 1:
        raise DatasetError(f"the episodes hold different view rays ({sorted(ray_sets)}); record them with one version")
    range_m = episodes[0].meta.view_rays["range_m"]
    return np.concatenate([np.asarray(e.view_rays_m, dtype=np.float32) / range_m for e in episodes])


def load_split(
    root: str | Path, seed: int = 0, val_fraction: float = 0.15, test_fraction: float = 0.15
) -> dict[str, list[str]]:
    """Check every episode of the dataset and split them by episode."""
    episodes = list_episodes(root)
    return split_episodes([e.name for e in episodes], seed, val_fraction, test_fraction)
