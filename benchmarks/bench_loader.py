"""Data loading vs training speed, measured in one run.

Prints the DataLoader's throughput (samples/s, with the worker count a user would use here)
and NetEmb's training step rate at the paper's input size (90x160, batch 32), and their ratio.
Target: loader >= 5x the training step rate, so data loading is never the bottleneck.
Frames are stored at 424x240 (a D415 mode) so the loader pays the real resize cost.

    python benchmarks/bench_loader.py [--workers 2] [--frames 600]
"""

from __future__ import annotations

import argparse
import tempfile
import time

import torch

from bench_train import plain_step_samples_per_s  # noqa: E402  (the same training step; benchmarks/ is on sys.path)
from fusionnav.data.dataset import FrameDataset
from fusionnav.data.episodes import list_episodes
from fusionnav.data.synthetic import write_synthetic_dataset
from fusionnav.data.transforms import InputConfig
from fusionnav.models import make_config
from fusionnav.train.loop import make_loader


def loader_samples_per_s(dataset: FrameDataset, workers: int, batch_size: int) -> float:
    loader = make_loader(dataset, batch_size, shuffle=True, num_workers=workers)
    iterator = iter(loader)
    next(iterator)  # start the workers before timing
    started, samples = time.perf_counter(), 0
    for color, depth, target in iterator:
        samples += len(target)
    return samples / (time.perf_counter() - started)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--frames", type=int, default=640)
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--train-steps", type=int, default=6)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = write_synthetic_dataset(tmp, episodes=4, frames_per_episode=args.frames // 4, height=240, width=424)
        names = [e.name for e in list_episodes(root)]
        dataset = FrameDataset(root, names, InputConfig((90, 160)))
        loader_rate = loader_samples_per_s(dataset, args.workers, args.batch_size)
    train_rate = plain_step_samples_per_s(make_config("netemb"), args.batch_size, args.train_steps, threads=0)
    print(f"torch threads: {torch.get_num_threads()}, loader workers: {args.workers}")
    print(f"loader (424x240 frames -> 90x160 inputs): {loader_rate:8.1f} samples/s")
    print(f"NetEmb training step (90x160, batch {args.batch_size}): {train_rate:8.1f} samples/s")
    print(f"ratio loader / training: {loader_rate / train_rate:.1f}x (target >= 5x)")


if __name__ == "__main__":
    main()
