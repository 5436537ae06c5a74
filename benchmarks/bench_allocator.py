"""What keeping freed memory in the process (`fusionnav.train.allocator`) saves a training step.

Each round starts two fresh processes one after the other, in alternating order: one with glibc's
allocator as it comes, one that calls `keep_freed_memory()` first, as `fusionnav train` does when
it makes its trainer. Each runs the training step (forward, MSE loss, backward, Adam) of NetEmb on
random tensors on one torch thread: the paper-size net at 90x160, batch 32, and the quick profile's
1/4-width net at 45x80, batch 64. It reports the median step time after warm-up steps, the minor
page faults per step and its peak resident memory. The speed-up is the ratio of the two processes'
step times within a round, then the median over rounds.

    python benchmarks/bench_allocator.py [--rounds 3] [--threads 1]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time

SCALES = {  # name: (ModelConfig overrides, batch)
    "paper": ({}, 32),
    "quick": ({"input_hw": (45, 80), "trunk_channels": [8, 16, 32, 32], "embed_dim": 128, "head_dims": [64, 32]}, 64),
}
STEPS = {"paper": (2, 5), "quick": (10, 60)}  # (warm-up, timed) steps


def measure(scale: str, kept: bool, threads: int) -> dict:
    """One process's figures for one scale (run in a child process)."""
    import torch

    from fusionnav.models import build_model, make_config
    from fusionnav.train.allocator import keep_freed_memory

    if kept and not keep_freed_memory():
        raise SystemExit("this C library does not take the allocator thresholds (glibc only)")
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    overrides, batch = SCALES[scale]
    net = build_model(make_config("netemb", **overrides)).train()
    optimizer = torch.optim.Adam(net.parameters(), 1e-4)
    h, w = net.config.input_hw
    color, depth, target = torch.rand(batch, 3, h, w), torch.rand(batch, 1, h, w), torch.rand(batch)

    def step() -> float:
        started = time.perf_counter()
        loss = torch.nn.functional.mse_loss(net(color, depth).squeeze(-1), target)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        return time.perf_counter() - started

    warm, timed = STEPS[scale]
    for _ in range(warm):
        step()
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    times = [step() for _ in range(timed)]
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return {
        "step_ms": 1e3 * statistics.median(times),
        "faults_per_step": (usage.ru_minflt - faults) / timed,
        "peak_rss_mb": usage.ru_maxrss / 1024,
    }


def child(scale: str, kept: bool, threads: int) -> dict:
    argv = [sys.executable, __file__, "--child", scale, "--threads", str(threads)] + (["--kept"] if kept else [])
    return json.loads(subprocess.run(argv, check=True, capture_output=True, text=True).stdout)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="torch threads per process (fusionnav train: 1)")
    parser.add_argument("--child", choices=SCALES, help=argparse.SUPPRESS)
    parser.add_argument("--kept", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(measure(args.child, args.kept, args.threads)))
        return 0
    summary = {}
    for scale in SCALES:
        rounds = []
        for k in range(args.rounds):
            order = (False, True) if k % 2 == 0 else (True, False)
            figures = {kept: child(scale, kept, args.threads) for kept in order}
            rounds.append(figures)
            as_is, kept = figures[False], figures[True]
            print(
                f"{scale} round {k + 1}: as it comes {as_is['step_ms']:.1f} ms/step, {as_is['faults_per_step']:.0f} "
                f"faults/step, {as_is['peak_rss_mb']:.0f} MB peak; kept {kept['step_ms']:.1f} ms/step, "
                f"{kept['faults_per_step']:.0f} faults/step, {kept['peak_rss_mb']:.0f} MB peak",
                flush=True,
            )
        speedup = statistics.median(r[False]["step_ms"] / r[True]["step_ms"] for r in rounds)
        summary[scale] = round(speedup, 3)
        print(f"{scale}: keeping freed memory makes the step {speedup:.2f}x as fast (median of {args.rounds} rounds)")
    print(json.dumps({"speedup": summary, "rounds": args.rounds, "threads": args.threads}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
