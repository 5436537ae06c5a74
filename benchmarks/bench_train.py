"""Training speed from memory vs streamed from disk, and how near the machine's matmul peak it is.

Quick scale (NetEmb at 45x80, the quick profile's 1/4-width sizes, batch 64, mirroring 0.5, 1
loader worker, 1 torch thread): `train_model` on a synthetic data set recorded at 160x90, with
`in_memory="on"` and `"off"` in alternating order over interleaved rounds; samples/s is training
frames x epochs / wall time of `train_model` (validation, checkpoints and, in memory, the one-off
preprocessing included). The ratio is taken within each round, then the median. Target: >= 5x.
CPU milliseconds per sample (this process and its loader worker) say the same on a busy machine,
where wall time depends on what else runs.

Then, on the same thread count: a float32 matmul peak (torch.mm of square matrices), the net's
training FLOP per sample (multiply-adds of its convolutions and FC layers x 2, x 3 for forward
and backward), and the achieved share of the peak for each path; the step rate of the net alone
(a plain loop on ready tensors) and through Lightning from memory (timed per batch after the
first), which shows what Lightning's per step costs; the same at the paper's scale (90x160, the
reference NetEmb, batch 32, random tensors through the in-memory path). Optionally a sweep of
batch sizes through `train_model` from memory.

    python benchmarks/bench_train.py [--rounds 3] [--epochs 2] [--batch-sizes 32 64 128 256]
"""

from __future__ import annotations

import argparse
import gc
import resource
import statistics
import tempfile
import time
from pathlib import Path

import lightning as L
import torch
import torch.nn.functional as F
from lightning.pytorch.callbacks import Callback

from fusionnav.data.in_memory import PreprocessedFrames
from fusionnav.data.synthetic import write_synthetic_dataset
from fusionnav.models import build_model, count_trainable_parameters, make_config
from fusionnav.train.allocator import keep_freed_memory
from fusionnav.train.config import TrainConfig
from fusionnav.train.loop import ImitationModule, make_trainer, memory_loader, torch_threads
from fusionnav.train.run_config import RunConfig
from fusionnav.train.trainer import train_model

QUICK_SIZES = {"trunk_channels": [8, 16, 32, 32], "embed_dim": 128, "head_dims": [64, 32]}
QUICK_INPUT_HW = (45, 80)
PAPER_INPUT_HW = (90, 160)


def quick_config(
    data_dir: Path, out_dir: Path, in_memory: str, batch_size: int, epochs: int, threads: int
) -> TrainConfig:
    return TrainConfig(
        model="netemb",
        data_dir=str(data_dir),
        out_dir=str(out_dir),
        input_hw=QUICK_INPUT_HW,
        model_overrides=dict(QUICK_SIZES),
        lr=3e-4,
        batch_size=batch_size,
        max_epochs=epochs,
        mirror_augment=0.5,
        num_workers=1,
        threads=threads,
        in_memory=in_memory,
        progress=False,
    )


def cpu_seconds() -> float:
    """CPU time of this process and its finished children (loader workers once they are joined)."""
    gc.collect()  # let a finished run's loader iterator join its workers
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def train_model_speed(config: TrainConfig) -> tuple[float, float]:
    """(training samples per wall second, CPU milliseconds per training sample) of one train_model call."""
    started, cpu_started = time.perf_counter(), cpu_seconds()
    run = train_model(config)
    seconds, cpu = time.perf_counter() - started, cpu_seconds() - cpu_started
    run_config = RunConfig.read(run)
    samples = run_config.data.frames["train"] * run_config.epochs_run
    return samples / seconds, 1e3 * cpu / samples


def training_flop_per_sample(net: torch.nn.Module, input_hw: tuple[int, int]) -> float:
    """2 FLOP per multiply-add of every Conv2d and Linear, x 3 for forward + backward."""
    macs = []

    def count(layer, inputs, output):
        if isinstance(layer, torch.nn.Conv2d):
            macs.append(
                output.numel() * layer.in_channels // layer.groups * layer.kernel_size[0] * layer.kernel_size[1]
            )
        else:
            macs.append(output.numel() * layer.in_features)

    hooks = [m.register_forward_hook(count) for m in net.modules() if isinstance(m, (torch.nn.Conv2d, torch.nn.Linear))]
    with torch.no_grad():
        net.eval()(torch.zeros(1, 3, *input_hw), torch.zeros(1, 1, *input_hw))
    for hook in hooks:
        hook.remove()
    return 2 * 3 * sum(macs)


def matmul_peak_flop_per_s(threads: int, sizes=(2048, 4096), repeats: int = 4) -> float:
    """The best float32 torch.mm rate over a few square sizes, on `threads` threads."""
    best = 0.0
    with torch_threads(threads):
        for n in sizes:
            a, b = torch.rand(n, n), torch.rand(n, n)
            torch.mm(a, b)
            for _ in range(repeats):
                started = time.perf_counter()
                torch.mm(a, b)
                best = max(best, 2 * n**3 / (time.perf_counter() - started))
    return best


def plain_step_samples_per_s(model_config, batch_size: int, steps: int, threads: int) -> float:
    """The net's training step alone: Adam on ready tensors, no loader, no Lightning."""
    torch.manual_seed(0)
    net = build_model(model_config).train()
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-4)
    height, width = model_config.input_hw
    color, depth = torch.rand(batch_size, 3, height, width), torch.rand(batch_size, 1, height, width)
    target = torch.rand(batch_size)
    with torch_threads(threads):
        for step in range(steps + 1):
            if step == 1:
                started = time.perf_counter()  # the first step warms up allocators
            optimizer.zero_grad()
            F.mse_loss(net(color, depth), target).backward()
            optimizer.step()
    return steps * batch_size / (time.perf_counter() - started)


class BatchTimer(Callback):
    """Wall time from the start of the second training batch to the end of the last."""

    def __init__(self):
        self.started, self.ended, self.samples = 0.0, 0.0, 0

    def on_train_batch_start(self, trainer, module, batch, batch_idx):
        if batch_idx == 1:
            self.started = time.perf_counter()

    def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx):
        if batch_idx >= 1:
            self.ended, self.samples = time.perf_counter(), self.samples + len(batch[2])

    def samples_per_s(self) -> float:
        return self.samples / (self.ended - self.started)


def lightning_memory_samples_per_s(model_config, batch_size: int, steps: int, threads: int, run_dir: Path) -> float:
    """Through Lightning from memory (random frames, mirroring 0.5), as train_model runs it; one epoch."""
    height, width = model_config.input_hw
    frames = batch_size * (steps + 1)
    generator = torch.Generator().manual_seed(0)
    data = PreprocessedFrames(
        torch.rand(frames, 3, height, width, generator=generator),
        torch.rand(frames, 1, height, width, generator=generator),
        torch.rand(frames, generator=generator) - 0.5,
    )
    L.seed_everything(0, verbose=False)
    module = ImitationModule(build_model(model_config), 1e-4, plateau_patience=-1)
    timer = BatchTimer()
    trainer = make_trainer(TrainConfig(progress=False, accelerator="cpu"), 1, [timer], run_dir, log_name="bench")
    with torch_threads(threads):
        trainer.fit(module, memory_loader(data, batch_size, True, mirror_probability=0.5))
    return timer.samples_per_s()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds of memory vs streaming")
    parser.add_argument("--epochs", type=int, default=2, help="epochs per train_model call")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--frames-per-episode", type=int, default=150)
    parser.add_argument("--batch-size", type=int, default=64, help="the quick profile's")
    parser.add_argument(
        "--batch-sizes",
        type=int,
        nargs="*",
        default=[],
        help="also sweep these batch sizes through train_model from memory",
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads (the quick profile's 1)")
    parser.add_argument("--paper-steps", type=int, default=4, help="timed steps at the paper's scale (0: skip)")
    args = parser.parse_args()
    keep_freed_memory()  # as fusionnav train's trainer does, so that every figure below is measured that way

    quick_net = make_config("netemb", input_hw=QUICK_INPUT_HW, **QUICK_SIZES)
    paper_net = make_config("netemb", input_hw=PAPER_INPUT_HW)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        data = write_synthetic_dataset(
            tmp / "data", episodes=args.episodes, frames_per_episode=args.frames_per_episode, height=90, width=160
        )
        rates: dict[str, list[float]] = {"on": [], "off": []}
        cpu_ms: dict[str, list[float]] = {"on": [], "off": []}
        ratios = []
        for round_index in range(args.rounds):
            order = ("on", "off") if round_index % 2 == 0 else ("off", "on")
            for choice in order:
                config = quick_config(
                    data, tmp / f"run-{round_index}-{choice}", choice, args.batch_size, args.epochs, args.threads
                )
                rate, cost = train_model_speed(config)
                rates[choice].append(rate)
                cpu_ms[choice].append(cost)
            ratios.append(rates["on"][-1] / rates["off"][-1])
            print(
                f"round {round_index + 1}: memory {rates['on'][-1]:7.1f}, streaming {rates['off'][-1]:7.1f} "
                f"samples/s, ratio {ratios[-1]:.2f}x; CPU {cpu_ms['on'][-1]:.2f} vs {cpu_ms['off'][-1]:.2f} "
                "ms per sample",
                flush=True,
            )
        sweep = {
            batch_size: train_model_speed(
                quick_config(data, tmp / f"sweep-{batch_size}", "on", batch_size, args.epochs, args.threads)
            )
            for batch_size in args.batch_sizes
        }
        plain = plain_step_samples_per_s(quick_net, args.batch_size, 10, args.threads)
        through_lightning = lightning_memory_samples_per_s(quick_net, args.batch_size, 10, args.threads, tmp / "pl")
        if args.paper_steps:
            paper_plain = plain_step_samples_per_s(paper_net, 32, args.paper_steps, args.threads)
            paper_lightning = lightning_memory_samples_per_s(
                paper_net, 32, args.paper_steps, args.threads, tmp / "pl-paper"
            )
    peak = matmul_peak_flop_per_s(args.threads)
    quick_flop = training_flop_per_sample(build_model(quick_net), QUICK_INPUT_HW)
    paper_flop = training_flop_per_sample(build_model(paper_net), PAPER_INPUT_HW)

    def share(samples_per_s: float, flop: float) -> str:
        return f"{samples_per_s * flop / 1e9:6.1f} GFLOP/s = {100 * samples_per_s * flop / peak:4.1f} % of peak"

    memory, streaming = statistics.median(rates["on"]), statistics.median(rates["off"])
    print(f"\ntorch threads: {args.threads}; float32 matmul peak (torch.mm): {peak / 1e9:.1f} GFLOP/s")
    print(
        f"quick NetEmb 45x80 ({count_trainable_parameters(build_model(quick_net)):,} parameters, "
        f"{quick_flop / 1e6:.1f} MFLOP per training sample), batch {args.batch_size}, mirroring 0.5, "
        f"{args.episodes * args.frames_per_episode} frames at 160x90, medians of {args.rounds} rounds:"
    )
    print(
        f"  train_model from memory:   {memory:7.1f} samples/s  {share(memory, quick_flop)}  "
        f"CPU {statistics.median(cpu_ms['on']):.2f} ms per sample"
    )
    print(
        f"  train_model streaming:     {streaming:7.1f} samples/s  {share(streaming, quick_flop)}  "
        f"CPU {statistics.median(cpu_ms['off']):.2f} ms per sample (with its loader worker)"
    )
    print(
        f"  ratio memory / streaming:  {statistics.median(ratios):.2f}x (per round {', '.join(f'{r:.2f}' for r in ratios)}; "
        "target >= 5x)"
    )
    print(f"  Lightning step from memory:{through_lightning:7.1f} samples/s  {share(through_lightning, quick_flop)}")
    print(
        f"  net step alone:            {plain:7.1f} samples/s  {share(plain, quick_flop)}  "
        f"(Lightning + loader cost {100 * (1 - through_lightning / plain):.0f} % of a step)"
    )
    print(
        f"  bounds on the ratio: the net step alone is {plain / streaming:.2f}x streaming, and a step at 100 % of "
        f"the matmul peak would be {peak / quick_flop / streaming:.2f}x; a ratio above these needs fewer FLOP per "
        "sample, not a faster loader"
    )
    for batch_size, (rate, cost) in sweep.items():
        print(f"  train_model from memory, batch {batch_size:4d}: {rate:7.1f} samples/s, CPU {cost:.2f} ms per sample")
    if args.paper_steps:
        print(
            f"paper NetEmb 90x160 ({count_trainable_parameters(build_model(paper_net)):,} parameters, "
            f"{paper_flop / 1e9:.2f} GFLOP per training sample), batch 32, {args.paper_steps} steps:"
        )
        print(f"  Lightning step from memory:{paper_lightning:7.1f} samples/s  {share(paper_lightning, paper_flop)}")
        print(f"  net step alone:            {paper_plain:7.1f} samples/s  {share(paper_plain, paper_flop)}")


if __name__ == "__main__":
    main()
