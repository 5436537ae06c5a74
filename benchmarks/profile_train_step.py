"""Where a training step's time goes: loader wait, preprocessing, forward, backward, optimizer, Lightning.

For each scale (quick: NetEmb at the quick profile's 1/4-width sizes, 45x80, batch 64, frames
recorded at 160x90; paper: the reference NetEmb at 90x160, batch 32, frames recorded at 424x240)
and each data path (streaming through one loader worker, as the quick profile streams, and from
memory), `trainer.fit` runs `--steps` training batches of a synthetic data set with the pieces
`fusionnav train` uses (`make_loader`, `ImitationModule`, `make_trainer`), mirroring 0.5, one torch
thread. Per step, after the first:

- loader wait: from the end of one batch to the start of the next (the main process waits for the
  loader there; Lightning's loop between batches is in it too);
- forward: `training_step` (the net, the loss, its `self.log`);
- backward: `loss.backward()`;
- optimizer: Adam's step and zero_grad;
- framework: the rest of the step (Lightning's closure, hooks, result collection).

Preprocessing is the loader's own work for one batch, timed alone in this process: reading the
memory maps, `preprocess`, augmentation and collation when streaming (done in the worker, so it
overlaps the step and shows in the wait only where the worker falls behind); gathering and
augmenting the batch from the tensors in memory.

    python benchmarks/profile_train_step.py [--steps 12] [--paper-steps 5]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import lightning as L
from lightning.pytorch.callbacks import Callback

from fusionnav.data.dataset import FrameDataset
from fusionnav.data.synthetic import write_synthetic_dataset
from fusionnav.data.transforms import InputConfig
from fusionnav.models import build_model, make_config
from fusionnav.train.config import TrainConfig
from fusionnav.train.loop import ImitationModule, make_loader, make_trainer, torch_threads

QUICK_SIZES = {"trunk_channels": [8, 16, 32, 32], "embed_dim": 128, "head_dims": [64, 32]}
SCALES = {  # name: (net sizes, input (h, w), recorded frames (h, w), batch size)
    "quick": (QUICK_SIZES, (45, 80), (90, 160), 64),
    "paper": ({}, (90, 160), (240, 424), 32),
}
PHASES = ("loader wait", "forward", "backward", "optimizer", "framework")


class ProfiledModule(ImitationModule):
    """ImitationModule with a stopwatch around each part of the step Lightning calls."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.seconds = {"forward": 0.0, "backward": 0.0, "optimizer": 0.0}

    def _timed(self, phase, call, *args, **kwargs):
        started = time.perf_counter()
        result = call(*args, **kwargs)
        self.seconds[phase] += time.perf_counter() - started
        return result

    def training_step(self, batch, batch_idx):
        return self._timed("forward", super().training_step, batch, batch_idx)

    def backward(self, loss, *args, **kwargs):
        self._timed("backward", super().backward, loss, *args, **kwargs)

    def optimizer_step(self, epoch, batch_idx, optimizer, optimizer_closure=None):
        # the closure (forward, zero_grad, backward) runs inside optimizer.step: its time is not the optimizer's
        def closure():
            self.seconds["optimizer"] += time.perf_counter()
            loss = optimizer_closure()
            self.seconds["optimizer"] -= time.perf_counter()
            return loss

        self._timed("optimizer", super().optimizer_step, epoch, batch_idx, optimizer, closure)

    def optimizer_zero_grad(self, epoch, batch_idx, optimizer):
        self._timed("optimizer", super().optimizer_zero_grad, epoch, batch_idx, optimizer)


class StepTimer(Callback):
    """Per step after the first: wall time of the step, of the wait before it, and the module's phases."""

    def __init__(self):
        self.rows: list[dict] = []
        self.batch_ended = None

    def on_train_batch_start(self, trainer, module, batch, batch_idx):
        self.started = time.perf_counter()
        self.waited = self.started - self.batch_ended if self.batch_ended is not None else None
        self.phases_before = dict(module.seconds)

    def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx):
        self.batch_ended = time.perf_counter()
        if self.waited is None:
            return
        row = {phase: module.seconds[phase] - self.phases_before[phase] for phase in module.seconds}
        row["loader wait"] = self.waited
        row["framework"] = (
            self.batch_ended
            - self.started
            - sum(module.seconds[p] - self.phases_before[p] for p in row if p in module.seconds)
        )
        self.rows.append(row)


def preprocessing_seconds(dataset: FrameDataset, batch_size: int, in_memory: bool) -> float:
    """The loader's work for one batch, in this process (median of a few batches)."""
    loader = make_loader(dataset, batch_size, True, 0, 0, in_memory)
    times = []
    iterator = iter(loader)
    for _ in range(min(5, len(loader))):
        started = time.perf_counter()
        next(iterator)
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def profile(scale: str, in_memory: bool, steps: int, data_root: Path, run_dir: Path) -> dict:
    sizes, input_hw, _, batch_size = SCALES[scale]
    names = sorted(p.name for p in (data_root / "episodes").iterdir())
    dataset = FrameDataset(data_root, names, InputConfig(input_hw), mirror_probability=0.5)
    with torch_threads(1):
        preprocessing = preprocessing_seconds(dataset, batch_size, in_memory)
        L.seed_everything(0, verbose=False)
        module = ProfiledModule(
            build_model(make_config("netemb", input_hw=input_hw, **sizes)), 1e-4, plateau_patience=-1
        )
        timer = StepTimer()
        config = TrainConfig(progress=False, accelerator="cpu")
        trainer = make_trainer(config, 1, [timer], run_dir, log_name="bench")
        trainer.fit(module, make_loader(dataset, batch_size, True, 0 if in_memory else 1, 0, in_memory))
    per_step = {phase: statistics.median(row[phase] for row in timer.rows) for phase in PHASES}
    return {"batch_size": batch_size, "steps": len(timer.rows), "preprocessing": preprocessing, **per_step}


def print_table(results: dict) -> None:
    columns = list(results)
    print("| phase | " + " | ".join(columns) + " |")
    print("|---|" + "---:|" * len(columns))
    for phase in (*PHASES, "preprocessing"):
        cells = []
        for column in columns:
            r = results[column]
            total = sum(r[p] for p in PHASES)
            share = f" ({100 * r[phase] / total:.0f} %)" if phase in PHASES else ""
            cells.append(f"{1e3 * r[phase]:.1f}{share}")
        label = f"{phase} (alone, per batch)" if phase == "preprocessing" else phase
        print(f"| {label} | " + " | ".join(cells) + " |")
    totals = [sum(results[c][p] for p in PHASES) for c in columns]
    print("| **step, ms** | " + " | ".join(f"**{1e3 * t:.1f}**" for t in totals) + " |")
    print("| samples/s | " + " | ".join(f"{results[c]['batch_size'] / t:.0f}" for c, t in zip(columns, totals)) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=12, help="timed steps at the quick scale")
    parser.add_argument("--paper-steps", type=int, default=5, help="timed steps at the paper scale (0: skip)")
    args = parser.parse_args()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for scale, steps in (("quick", args.steps), ("paper", args.paper_steps)):
            if not steps:
                continue
            _, _, (height, width), batch_size = SCALES[scale]
            frames = batch_size * (steps + 2)
            data = write_synthetic_dataset(
                tmp / scale, episodes=4, frames_per_episode=-(-frames // 4), height=height, width=width
            )
            for in_memory in (False, True):
                path = "memory" if in_memory else "streaming"
                results[f"{scale} {path} (ms)"] = profile(scale, in_memory, steps, data, tmp / f"{scale}-{path}")
    print(
        "NetEmb training step, median ms per batch after the first, 1 torch thread, mirroring 0.5; "
        "quick: 45x80 batch 64, paper: 90x160 batch 32"
    )
    print_table(results)


if __name__ == "__main__":
    main()
