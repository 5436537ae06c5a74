"""What `--profile paper` costs: per-epoch time and peak memory of the paper-size nets at 90x160.

For each reference net (NetEmb 21.0 M, NetConEmb 28.2 M, NetGated 20.2 M parameters) this measures,
each in a fresh process so peak memory is its own: training samples/s of the plain step
(`bench_train.plain_step_samples_per_s`: Adam, MSE, batch 32, random tensors at 90x160) on this CPU, peak resident memory, and the training FLOP per
sample; then the per-epoch time of the paper profile's data set here, and on a GPU at an assumed
sustained share of its float32 (TF32) throughput, which the output states.

    python benchmarks/bench_paper_scale.py [--steps 6] [--threads 2] [--frames 60000]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys

NETS = ("netemb", "netconemb", "netgated")


def measure(net: str, steps: int, threads: int, batch_size: int) -> dict:
    sys.path.insert(0, __file__.rsplit("/", 1)[0])
    from bench_train import plain_step_samples_per_s, training_flop_per_sample  # noqa: E402  (bench_train's step and FLOP count)
    from fusionnav.models import build_model, count_trainable_parameters, make_config

    config = make_config(net, input_hw=(90, 160))
    model = build_model(config)
    return {
        "net": net,
        "parameters": count_trainable_parameters(model),
        "samples_per_s": plain_step_samples_per_s(config, batch_size, steps, threads),
        "flop_per_sample": training_flop_per_sample(model, (90, 160)),
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=6, help="timed training steps per net (default: 6)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default: 2)")
    parser.add_argument("--batch-size", type=int, default=32, help="the paper profile's batch (default: 32)")
    parser.add_argument(
        "--frames",
        type=int,
        default=60_000,
        help="training frames per epoch to estimate for (default: 60,000, about the paper "
        "profile's 120 full-length demonstrations at 5 Hz, 70 %% of them for training)",
    )
    parser.add_argument(
        "--gpu-tflops",
        type=float,
        default=60.0,
        help="assumed sustained TF32 throughput of one GPU for these convolutions, TFLOP/s "
        "(default: 60, about 1/8 of an H100's dense TF32 peak)",
    )
    parser.add_argument("--one", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(measure(args.one, args.steps, args.threads, args.batch_size)))
        return
    print(
        f"paper-size nets at 90x160, batch {args.batch_size}, {args.threads} CPU threads, {args.steps} steps each; "
        f"epochs of {args.frames:,} training frames"
    )
    print(
        f"{'net':10} {'params':>11} {'GFLOP/sample':>12} {'CPU samples/s':>13} {'peak RSS MiB':>12} "
        f"{'CPU min/epoch':>13} {'GPU s/epoch*':>12}"
    )
    for net in NETS:
        out = subprocess.run(
            [
                sys.executable,
                __file__,
                "--one",
                net,
                "--steps",
                str(args.steps),
                "--threads",
                str(args.threads),
                "--batch-size",
                str(args.batch_size),
            ],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        r = json.loads(out.strip().splitlines()[-1])
        cpu_min = args.frames / r["samples_per_s"] / 60
        gpu_s = args.frames * r["flop_per_sample"] / (args.gpu_tflops * 1e12)
        print(
            f"{net:10} {r['parameters']:>11,} {r['flop_per_sample'] / 1e9:>12.2f} {r['samples_per_s']:>13.1f} "
            f"{r['peak_rss_mib']:>12.0f} {cpu_min:>13.1f} {gpu_s:>12.1f}"
        )
    print(
        f"* compute only, at an assumed {args.gpu_tflops:g} TFLOP/s sustained; loading 424x240 frames from disk "
        "and preprocessing them is then the likely bound (benchmarks/bench_loader.py)"
    )


if __name__ == "__main__":
    main()
