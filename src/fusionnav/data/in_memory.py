"""Training from memory: a FrameDataset preprocessed once into tensors, served a whole batch at a time.

For data sets that fit in RAM (the quick scale: a few thousand frames, ~60 kB each at 45x80), the
streaming path's per-sample work (a memory-map read, `preprocess`, augmentation, collation) costs
as much as the small nets' training step. Here every frame goes through the same `preprocess`
once, so the values are those the streaming path yields; an epoch is then a seeded permutation
cut into batches, each gathered from the tensors by indexing and augmented vectorised, with the
probabilities and semantics of `FrameDataset` (modality dropout zeroes one input, color or depth
with p 0.5 each; mirroring flips both images left-right and negates the angular velocity; color
jitter scales each sample's color by gains drawn as `fusionnav.data.transforms.color_gains` draws them).

All the randomness of an epoch (order, dropout, mirroring, color gains) comes from one generator seeded by
(seed, epoch), so a run is reproducible from its seed and a resumed run draws the epochs it has
left as an uninterrupted run would.

With a frame cache directory (`train --frame-cache DIR`; `reproduce` keeps one per study), each
episode's preprocessed frames are also written there once, as one float32 array (N, 4, h, w) of
color and depth, and every later run on that episode at that input size reads them instead of
preprocessing again: a study trains some twenty runs on the same episodes. A cached file is named
by the episode's files (device, inode, size, modification time) and the input settings, so a
re-recorded episode or another input size is preprocessed anew, and hard links share one file.
Cached frames are unmasked; a single-modality dataset zeroes its other input after reading them,
as `preprocess` does.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler
from tqdm import tqdm

from fusionnav.atomic import atomic_path
from fusionnav.data.dataset import FrameDataset
from fusionnav.data.episodes import Episode
from fusionnav.data.transforms import (
    InputConfig,
    apply_modality,
    color_gains,
    color_orders,
    jitter_color,
    preprocess,
    reorder_color,
)

log = logging.getLogger(__name__)
# frame caches a write failed in: warned about once and not tried again (per process)
_UNWRITABLE_CACHES: set[Path] = set()

MEMORY_CAP_BYTES = 4 * 2**30  # never hold more than this in memory, whatever the machine has
MEMORY_SHARE = 0.25  # nor more than this share of the memory available when training starts
PREPROCESS_CHUNK_FRAMES = 256
_CACHE_FORMAT = 1  # raise when what a cached file holds changes


def available_memory_bytes() -> int | None:
    """MemAvailable from /proc/meminfo (Linux), else free physical pages; None when unknown."""
    try:
        with open("/proc/meminfo") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def fits_in_memory(nbytes: int) -> bool:
    """Whether `nbytes` of preprocessed frames fit comfortably: at most 4 GiB and at most a quarter
    of the memory available now (two runs side by side each take their own copy)."""
    available = available_memory_bytes()
    budget = MEMORY_CAP_BYTES if available is None else min(MEMORY_CAP_BYTES, MEMORY_SHARE * available)
    return nbytes <= budget


def preprocessed_nbytes(dataset: FrameDataset) -> int:
    """Bytes the dataset's frames take preprocessed: float32 color (3, h, w), depth (1, h, w), label."""
    height, width = dataset.input_config.input_hw
    return len(dataset) * 4 * (4 * height * width + 1)


class BatchPlan(NamedTuple):
    """One batch: which samples, and which of them lose color, lose depth, or are mirrored ((B,) bools);
    with color jitter, each sample's color gains (B, 3), else None."""

    indices: torch.Tensor
    zero_color: torch.Tensor
    zero_depth: torch.Tensor
    mirrored: torch.Tensor
    color_gains: torch.Tensor | None = None
    color_orders: torch.Tensor | None = None


class EpochBatches(Sampler[BatchPlan]):
    """The BatchPlans of an epoch, drawn from a generator seeded by (seed, epoch).

    Lightning calls `set_epoch` before every epoch, resumed runs included. The draws per sample
    follow `FrameDataset.__getitem__`: dropout with `modality_dropout`, then color or depth with
    p 0.5 each; mirroring with `mirror_probability`; color gains with `color_jitter` (drawn only when
    it is > 0, so a run without jitter draws what it drew before jitter existed).
    """

    def __init__(
        self,
        frames: int,
        batch_size: int,
        shuffle: bool,
        seed: int = 0,
        modality_dropout: float = 0.0,
        mirror_probability: float = 0.0,
        color_jitter: float = 0.0,
        color_shuffle: float = 0.0,
    ):
        self.frames, self.batch_size, self.shuffle, self.seed = frames, batch_size, shuffle, seed
        self.modality_dropout, self.mirror_probability = modality_dropout, mirror_probability
        self.color_jitter, self.color_shuffle = color_jitter, color_shuffle
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return math.ceil(self.frames / self.batch_size)

    def __iter__(self):
        epoch_seed = int(np.random.SeedSequence([self.seed, self.epoch]).generate_state(1, np.uint64)[0])
        generator = torch.Generator().manual_seed(epoch_seed)
        order = torch.randperm(self.frames, generator=generator) if self.shuffle else torch.arange(self.frames)
        for indices in order.split(self.batch_size):
            size = len(indices)
            dropped = torch.rand(size, generator=generator) < self.modality_dropout
            keeps_color = torch.rand(size, generator=generator) < 0.5
            mirrored = torch.rand(size, generator=generator) < self.mirror_probability
            gains = color_gains(size, self.color_jitter, generator) if self.color_jitter else None
            orders = color_orders(size, self.color_shuffle, generator) if self.color_shuffle else None
            yield BatchPlan(indices, dropped & ~keeps_color, dropped & keeps_color, mirrored, gains, orders)


class PreprocessedFrames(Dataset):
    """Preprocessed frames in memory: color (N, 3, h, w), depth (N, 1, h, w), angular velocity (N,) rad/s,
    and, when the dataset has them, view rays (N, R) as fractions of their range.

    Indexed by a BatchPlan, it returns the whole augmented batch, as a DataLoader collates it from
    FrameDataset samples; indexed by an int, one unaugmented sample.
    """

    def __init__(
        self,
        color: torch.Tensor,
        depth: torch.Tensor,
        angular_velocity_radps: torch.Tensor,
        view_rays: torch.Tensor | None = None,
    ):
        self.color, self.depth, self.angular_velocity_radps = color, depth, angular_velocity_radps
        self.view_rays = view_rays

    @classmethod
    def from_dataset(
        cls, dataset: FrameDataset, progress: bool = False, cache_dir: str | Path | None = None
    ) -> PreprocessedFrames:
        """Every frame of `dataset` through `preprocess` (with its modality mask), once, or read from
        `cache_dir` where an earlier run wrote them; a progress bar appears when this takes over a
        second and `progress` is set."""
        height, width = dataset.input_config.input_hw
        color = torch.empty((len(dataset), 3, height, width))
        depth = torch.empty((len(dataset), 1, height, width))
        start = 0
        with tqdm(
            total=len(dataset),
            desc="preprocessing frames into memory",
            unit="frame",
            delay=1.0,
            leave=False,
            disable=not progress,
        ) as bar:
            for episode in dataset.episodes():
                frames = (
                    preprocessed_episode(episode, dataset.input_config)
                    if cache_dir is None
                    else cached_frames(episode, dataset.input_config, Path(cache_dir))
                )
                stop = start + len(frames)
                color[start:stop], depth[start:stop] = torch.from_numpy(frames[:, :3]), torch.from_numpy(frames[:, 3:])
                bar.update(stop - start)
                start = stop
        color, depth = apply_modality(color, depth, dataset.modality)  # as `preprocess` masks: its last step
        rays = torch.from_numpy(dataset.view_rays.copy()) if dataset.view_rays is not None else None
        return cls(color, depth, torch.from_numpy(dataset.angular_velocity_radps.copy()), rays)

    def __len__(self) -> int:
        return len(self.angular_velocity_radps)

    def __getitem__(self, plan: BatchPlan | int):
        rays = self.view_rays
        if not isinstance(plan, BatchPlan):
            sample = self.color[plan], self.depth[plan], self.angular_velocity_radps[plan]
            return sample if rays is None else (*sample, rays[plan])
        color, depth, angular_velocity = (
            t.index_select(0, plan.indices)  # copies, safe to edit in place
            for t in (self.color, self.depth, self.angular_velocity_radps)
        )
        color.index_fill_(0, plan.zero_color.nonzero().squeeze(1), 0.0)
        depth.index_fill_(0, plan.zero_depth.nonzero().squeeze(1), 0.0)
        mirrored = plan.mirrored.nonzero().squeeze(1)
        for images in (color, depth):
            images.index_copy_(0, mirrored, images.index_select(0, mirrored).flip(-1))
        angular_velocity = torch.where(plan.mirrored, -angular_velocity, angular_velocity)
        if plan.color_gains is not None:
            color = jitter_color(color, plan.color_gains)
        if plan.color_orders is not None:
            color = reorder_color(color, plan.color_orders)
        if rays is None:
            return color, depth, angular_velocity
        rays = rays.index_select(0, plan.indices)
        rays.index_copy_(0, mirrored, rays.index_select(0, mirrored).flip(-1))
        return color, depth, angular_velocity, rays


def cache_file(episode: Episode, input_config: InputConfig, cache_dir: Path) -> Path:
    """Where `episode`'s frames preprocessed for `input_config` are cached: the name changes with the
    episode's files (device, inode, size, modification time) and the input settings. Hard links to
    the same files (the DAgger stage's aggregated data set) share one cached file."""
    files = [episode.path / name for name in ("meta.json", "frames.csv", "color.u8", "depth.u16")]
    stats = [(f.name, f.stat()) for f in files if f.exists()]
    stamp = [(name, st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns) for name, st in stats]
    key = json.dumps([_CACHE_FORMAT, stamp, input_config.to_json()], sort_keys=True, default=list)
    return cache_dir / f"{episode.name}-{hashlib.sha1(key.encode()).hexdigest()[:16]}.npy"


def preprocessed_episode(episode: Episode, input_config: InputConfig) -> np.ndarray:
    """Every frame of `episode` through `preprocess`, unmasked, as float32 (N, 4, h, w): color, then depth."""
    frames = np.empty((len(episode), 4, *input_config.input_hw), np.float32)
    for start in range(0, len(episode), PREPROCESS_CHUNK_FRAMES):
        stop = min(start + PREPROCESS_CHUNK_FRAMES, len(episode))
        color, depth = preprocess(
            episode.color[start:stop], episode.depth[start:stop], episode.meta.depth_scale_m, input_config
        )
        frames[start:stop, :3], frames[start:stop, 3:] = color.numpy(), depth.numpy()
    return frames


def cached_frames(episode: Episode, input_config: InputConfig, cache_dir: Path) -> np.ndarray:
    """`preprocessed_episode`, read from `cache_dir`, or computed and written there first (atomically:
    runs side by side may race to write the same file, and either copy is whole)."""
    path = cache_file(episode, input_config, cache_dir)
    if path.exists():
        try:
            frames = np.load(path)
            if frames.shape == (len(episode), 4, *input_config.input_hw) and frames.dtype == np.float32:
                return frames
        except (OSError, ValueError, EOFError):
            pass  # damaged: preprocess again and replace it
    frames = preprocessed_episode(episode, input_config)
    if cache_dir in _UNWRITABLE_CACHES:
        return frames
    try:
        cache_dir.mkdir(parents=True, exist_ok=True)
        with atomic_path(path, f"{path.name}.{os.getpid()}.tmp") as tmp, open(tmp, "wb") as out:
            np.save(out, frames)
    except OSError as err:  # a full disk, say: the frames are in hand, so the run goes on without caching them
        _UNWRITABLE_CACHES.add(cache_dir)
        log.warning(
            f"fusionnav: warning: the frame cache {cache_dir} cannot be written ({err}); training goes on without it"
        )
    return frames
