"""How much does closed-loop success vary between training runs of one net? Each net, 3 training seeds.

Every net is trained with the quick profile's recipe (scripts/drive_study.py's `cls_pitch15` arm: 60
demonstrations from a camera tilted 15° down, 10 epochs keeping the last, nearness depth, turn classes,
color jitter 0.9; `--arm cls_cjit09`, `cls20` or `base` for earlier recipes) on the same demonstrations
with training seeds 0, 1, 2 (weight init, shuffling, augmentation draws; the split is fixed), and drives the same tuning-block worlds. Per
cell it prints each seed's successes, the mean and the spread (max - min), then for each pair of nets
whether the gap between their means is larger than the larger of their two spreads: only then does
the table call one net better.

    .venv/bin/python scripts/seed_spread.py OUT [--seeds 0 1 2] [--trials 50] [--arm cls20]
    .venv/bin/python scripts/seed_spread.py OUT --nets netconemb &   # two at a time, then
    .venv/bin/python scripts/seed_spread.py OUT --nets netgated; wait
    .venv/bin/python scripts/seed_spread.py OUT                      # the table, from the cache

Results go to OUT/results.json (shared with drive_study.py's cache) and OUT/spread.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from itertools import combinations
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import drive_study  # noqa: E402

NETS = ("netemb", "netconemb", "netgated")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--trials", type=int, default=50, help="trials per cell (default: 50)")
    parser.add_argument("--cells", nargs="+", default=["known-short", "unknown-short"])
    parser.add_argument(
        "--arm", default="cls_pitch15", choices=list(drive_study.ARMS), help="the recipe (default: cls_pitch15)"
    )
    parser.add_argument(
        "--nets", nargs="+", default=list(NETS), choices=NETS, help="train and drive only these (the table needs all)"
    )
    args = parser.parse_args(argv)
    for net in args.nets:
        for seed in args.seeds:
            drive_study.main(
                [
                    str(args.out),
                    "--arms",
                    args.arm,
                    "--set",
                    f'net="{net}"',
                    "--set",
                    f"train_seed={seed}",
                    f"--suffix=-{net}-s{seed}",
                    "--cells",
                    *args.cells,
                    "--trials",
                    str(args.trials),
                ]
            )
    if set(args.nets) != set(NETS):
        return 0  # another run, with the other nets, writes the table
    results = json.loads((args.out / "results.json").read_text())
    lines = ["| net | cell | successes per training seed | mean | spread (max − min) |", "|---|---|---|---|---|"]
    stats: dict[tuple[str, str], tuple[float, int]] = {}
    for net in NETS:
        for cell in args.cells:
            counts = [sum(results[f"{args.arm}-{net}-s{s}"]["cells"][cell].values()) for s in args.seeds]
            mean, spread = sum(counts) / len(counts), max(counts) - min(counts)
            stats[net, cell] = mean, spread
            lines.append(
                f"| {net} | {cell} | {' / '.join(map(str, counts))} of {args.trials} | {mean:.1f} | {spread} |"
            )
    lines += ["", "| pair | cell | gap between means | larger spread | one net better? |", "|---|---|---|---|---|"]
    for a, b in combinations(NETS, 2):
        for cell in args.cells:
            gap = stats[a, cell][0] - stats[b, cell][0]
            spread = max(stats[a, cell][1], stats[b, cell][1])
            verdict = (
                f"{a if gap > 0 else b} (gap exceeds the spread)"
                if abs(gap) > spread
                else "no: the gap is within one net's spread between training runs"
            )
            lines.append(f"| {a} vs {b} | {cell} | {gap:+.1f} | {spread} | {verdict} |")
    (args.out / "spread.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
