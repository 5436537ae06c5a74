"""DIR/report.md: the paper's tables with our numbers beside the paper's, success rates, figures.

Every number in the report is read from the files the stages wrote (tables/*.json,
trials/*/summary.json, trials/*/*/trials.json, latency.json, runs/*/config.json), never computed a
second way.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from fusionnav import checks, paper  # noqa: E402
from fusionnav.evaluate.metrics import table2_markdown, table3_markdown  # noqa: E402
from fusionnav.modalities import MODALITIES  # noqa: E402
from fusionnav.models.registry import DISPLAY_NAMES  # noqa: E402
from fusionnav.reproduce.profiles import NETS  # noqa: E402
from fusionnav.sim.failures import (  # noqa: E402
    FAILURE_CLASSES,
    PASSED_WITHIN_M,
    STUCK_PROGRESS_M,
    STUCK_WINDOW_S,
    failure_details,
)
from fusionnav.sim.seeds import HEADLINE_SEED_START, TRIAL_SEED_START, TUNING_SEED_START  # noqa: E402
from fusionnav.sim.world_params import world_params  # noqa: E402
from fusionnav.train.curves import read_loss_curve_csv  # noqa: E402

QUICK_TARGET = 0.95  # the quick profile's best net, known family, fused input
# The quick profile's closed-loop targets: (what, which cells, least success rate of each cell).
TARGETS = (
    (
        "every net, known family, fused",
        lambda c: (
            c["worlds"] == "profile" and "+" not in c["net"] and c["family"] == "known" and c["modality"] == "fused"
        ),
        0.90,
    ),
    (
        "every net, unknown family, fused",
        lambda c: (
            c["worlds"] == "profile" and "+" not in c["net"] and c["family"] == "unknown" and c["modality"] == "fused"
        ),
        0.85,
    ),
    ("every net, full-length worlds, fused", lambda c: c["worlds"] == "full-length", 0.80),
    (
        "modality-dropout nets, depth only",
        lambda c: c["worlds"] == "profile" and "+" in c["net"] and c["modality"] == "depth",
        0.85,
    ),
)


def _stage(out_dir: Path, name: str) -> dict:
    return checks.read_json(out_dir / "stages" / f"{name}.json", "stage marker")["result"]


def _display(label: str) -> str:
    net, _, extra = label.partition("+")
    return DISPLAY_NAMES.get(net, net) + (" + modality dropout" if extra else "")


def table1_markdown(rows: dict) -> str:
    rates = sorted({float(lr) for row in rows.values() for lr in row["train_loss_by_lr"]} | set(paper.TABLE1["netemb"]))
    lines = ["| Network / LR | " + " | ".join(f"{lr:.0e}" for lr in rates) + " |", "|" + "---|" * (len(rates) + 1)]
    for source, table in (
        ("ours (sim)", {n: {float(k): v for k, v in r["train_loss_by_lr"].items()} for n, r in rows.items()}),
        ("paper (real robot)", paper.TABLE1),
    ):
        for net in NETS:
            losses = table.get(net, {})
            best = min(losses, key=losses.get) if losses else None
            cells = [
                ("**{:.6f}**" if lr == best else "{:.6f}").format(losses[lr]) if lr in losses else "–" for lr in rates
            ]
            lines.append(f"| {DISPLAY_NAMES[net]}, {source} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_loss_curves(out_dir: Path, path: Path) -> None:
    fig, axes = plt.subplots(1, len(NETS), figsize=(4.2 * len(NETS), 3.4), dpi=110, sharey=True)
    for ax, net in zip(axes, NETS):
        curve = read_loss_curve_csv(out_dir / "runs" / net / "loss_curve.csv")
        epochs = [r["epoch"] for r in curve]
        ax.plot(epochs, [r["train_loss"] for r in curve], "o-", ms=3, label="training")
        ax.plot(epochs, [r["val_loss"] for r in curve], "s-", ms=3, label="validation")
        ax.set_yscale("log")
        ax.set_title(DISPLAY_NAMES[net])
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("MSE loss (rad/s)$^2$")
    axes[0].legend()
    fig.suptitle("Training and validation loss (simulation; cf. the paper's Fig. 7)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_success_rates(cells: list[dict], families: list[str], path: Path) -> None:
    labels = list(dict.fromkeys(c["net"] for c in cells))
    modalities = list(dict.fromkeys(c["modality"] for c in cells))
    fig, axes = plt.subplots(1, len(families), figsize=(6.5 * len(families), 3.8), dpi=110, sharey=True, squeeze=False)
    width = 0.8 / len(modalities)
    for ax, family in zip(axes[0], families):
        for m, modality in enumerate(modalities):
            chosen = [
                (
                    i,
                    next(
                        (c for c in cells if c["net"] == label and c["family"] == family and c["modality"] == modality),
                        None,
                    ),
                )
                for i, label in enumerate(labels)
            ]
            chosen = [(i, c) for i, c in chosen if c is not None]  # not every net is driven with every input
            rates = [c["success_rate"] for _, c in chosen]
            errors = [
                [r - c["ci95"][0] for r, (_, c) in zip(rates, chosen)],
                [c["ci95"][1] - r for r, (_, c) in zip(rates, chosen)],
            ]
            xs = [i + (m - (len(modalities) - 1) / 2) * width for i, _ in chosen]
            ax.bar(xs, rates, width, yerr=errors, capsize=2, label=f"{modality} input")
        ax.set_xticks(
            range(len(labels)),
            [_display(label).replace(" + modality dropout", "\n+ dropout") for label in labels],
            fontsize=8,
        )
        ax.set_title(f"{family} family ({chosen[0][1]['trials']} trials per bar, 95% CI)")
        ax.set_ylim(0, 1.05)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("success rate")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def success_markdown(cells: list[dict], with_paper: bool) -> str:
    header = "| Network | Input | Family | Successes / trials | Success rate | 95% CI | Collisions |"
    if with_paper:
        header += " Paper (real robot) |"
    lines = [header, "|" + "---|" * (header.count("|") - 1)]
    for c in cells:
        row = [
            _display(c["net"]),
            c["modality"],
            c["family"],
            f"{c['successes']}/{c['trials']}",
            f"{100 * c['success_rate']:.0f}%",
            f"{100 * c['ci95'][0]:.0f}–{100 * c['ci95'][1]:.0f}%",
            str(c.get("collisions", "–")),
        ]
        if with_paper:
            reported = paper.SUCCESS.get((c["net"], c["modality"]), {})
            row.append(reported.get(c["family"], f"{reported['pooled']} (both environments)" if reported else "–"))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def failures_markdown(cells: list[dict]) -> list[str]:
    """Report lines: per net x input x family, how many trials failed for each reason, from each
    cell's `failures` counts (its trials.json's; `fusionnav.sim.failures` says how each is decided)."""
    lines = [
        "## Why closed-loop trials failed",
        "",
        "Each failed trial's class is decided from the world where it ended: the wall (on a straight, or "
        "within one corridor width of a corner or bend), standing obstacle or walking person it touched; "
        f"for a timeout, `stuck` when the robot got less than {STUCK_PROGRESS_M:g} m further along the corridor "
        f"in its last {STUCK_WINDOW_S:g} s; "
        "`nonfinite_command` when the net output NaN or inf. In brackets, the collisions that were *side-on*: "
        "they touched the robot further round than the camera's half field of view from its heading, so the "
        "robot turned or drifted into something its frame no longer showed; for obstacles, the kinds touched. "
        "Replay and film failures with "
        "`fusionnav navigate RUN --video K`.",
        "",
        "| Network | Input | Family | failed / trials | " + " | ".join(FAILURE_CLASSES) + " |",
        "|" + "---|" * (4 + len(FAILURE_CLASSES)),
    ]
    for c in cells:
        counts = c.get("failures")  # absent in trial files written before failures were classified
        family = c["family"] + (" (full length)" if c.get("worlds") == "full-length" else "")
        row = [
            _display(c["net"]),
            c["modality"],
            family,
            f"{c['trials'] - c['successes']}/{c['trials']}",
            *(_failure_count(counts, c.get("side_on"), kind, c.get("obstacle_kinds")) for kind in FAILURE_CLASSES),
        ]
        lines.append("| " + " | ".join(row) + " |")
    return [*lines, ""]


def _failure_count(counts: dict | None, side_on: dict | None, kind: str, obstacle_kinds: dict | None = None) -> str:
    if not counts:
        return "–"
    side = (side_on or {}).get(kind, 0)
    return f"{counts[kind]}{failure_details(side, obstacle_kinds if kind == 'obstacle' else None)}"


def clearance_markdown(cells: list[dict], demonstrator_cells: list[dict]) -> list[str]:
    """Report lines: how close the fused nets' trials came to walls, walkers and each obstacle kind,
    beside the demonstrator's in the same worlds (its success there too), from each cell's
    `closest_approach_m` (cells from before clearances were measured are left out)."""
    fused = [c for c in cells if c["modality"] == "fused"]
    measured = [c for c in fused if c.get("closest_approach_m")]
    rows = measured + [c for c in demonstrator_cells if c.get("closest_approach_m")]
    if not rows:
        return []
    unmeasured = (
        f" {len(fused) - len(measured)} of the nets' {len(fused)} fused cells were driven before clearances were "
        "measured and are left out (delete their trial directories and rerun to drive them again)."
        if len(measured) < len(fused)
        else ""
    )
    found = {kind for c in rows for kind in c["closest_approach_m"]}
    kinds = [k for k in ("wall", "walker") if k in found] + sorted(found - {"wall", "walker"})
    success = ", ".join(f"{c['successes']}/{c['trials']} {c['family']} ({c['worlds']})" for c in demonstrator_cells)
    lines = [
        "## How close the robot came to things",
        "",
        "Over each trial, the closest the robot's edge came to a wall, a walking person and each kind of "
        f"standing obstacle it passed (came within {PASSED_WITHIN_M:g} m of), in metres (0: it touched), as the "
        "median over the cell's trials that passed that kind, with the 10th percentile in brackets. The "
        "demonstrator that labelled the data drives the same worlds (noise off, from the true geometry) as the "
        "yardstick" + (f"; it reached the goal in {success}." if success else ".") + unmeasured,
        "",
        "| Network | Family | worlds | " + " | ".join(kinds) + " |",
        "|" + "---|" * (3 + len(kinds)),
    ]
    for c in rows:
        gaps = c["closest_approach_m"]
        cells_text = [f"{gaps[k]['median']:.2f} ({gaps[k]['p10']:.2f})" if k in gaps else "–" for k in kinds]
        lines.append(f"| {_display(c['net'])} | {c['family']} | {c['worlds']} | " + " | ".join(cells_text) + " |")
    return [*lines, ""]


def full_length_markdown(cells: list[dict], profile) -> list[str]:
    if not cells:
        return []
    sizes = "; ".join(
        f"{family}: {p.length_m[0]:g}–{p.length_m[1]:g} m, {p.turns[0]}–{p.turns[1]} turns"
        for family, p in ((f, world_params(f)) for f in profile.trials.families)
    )
    return [
        "## Closed-loop trials in full-length worlds",
        "",
        f"Every net with fused input in each family's default worlds ({sizes}), "
        f"{profile.trials.full_length_trials} trials each, the worlds `fusionnav navigate` drives without "
        "`--world-param`; the nets were trained on the profile's own worlds.",
        "",
        success_markdown(cells, with_paper=False),
    ]


def _top_failures(cell: dict, count: int = 3) -> str:
    failures = sorted(((n, k) for k, n in (cell.get("failures") or {}).items() if n), reverse=True)
    return ", ".join(f"{n} {k}" for n, k in failures[:count]) or "no failure class recorded"


def _target_row(what: str, cell: dict, rate: float) -> tuple[str, bool]:
    met = cell["success_rate"] >= rate
    short = round(100 * (rate - cell["success_rate"]))
    verdict = "yes" if met else f"no, {short} point{'' if short == 1 else 's'} short"
    return (
        f"| {what} | {_display(cell['net'])}, {cell['family']} | {cell['successes']}/{cell['trials']} | "
        f"{100 * cell['success_rate']:.0f}% | ≥ {100 * rate:.0f}% | {verdict} | "
        f"{'' if met else _top_failures(cell)} |"
    ), met


def _points_from_bar(rate: float) -> str:
    """'+3 points from the bar', '-1 point from the bar' for a success rate against the quick profile's bar."""
    points = round(100 * (rate - QUICK_TARGET))
    return f"{points:+d} point{'' if abs(points) == 1 else 's'} from the bar"


def targets_markdown(cells: list[dict]) -> list[str]:
    """The quick profile's closed-loop targets against the measured cells; a missed one says by how much
    and how its trials failed."""
    lines = [
        "## Closed-loop targets (quick profile)",
        "",
        "| target | cell | successes | rate | target rate | met | failures where missed |",
        "|---|---|---|---|---|---|---|",
    ]
    results = []
    for what, chosen, rate in TARGETS:
        results += [_target_row(what, c, rate) for c in cells if chosen(c)]
    known_fused = [c for c in cells if TARGETS[0][1](c)]
    if known_fused:
        results.append(
            _target_row(
                "the best net, known family, fused", max(known_fused, key=lambda c: c["success_rate"]), QUICK_TARGET
            )
        )
    missed = sum(not met for _, met in results)
    lines += [row for row, _ in results]
    lines += ["", f"{missed} of {len(results)} target cells missed." if missed else "Every target met.", ""]
    return lines


def saliency_markdown(out_dir: Path, figures: Path, frames: int = 4) -> list[str]:
    """Report lines: each fused net's saliency figure and its color share (`fusionnav saliency`)."""
    from fusionnav.evaluate.saliency import describe, saliency_report

    lines = [
        "## Beyond the paper: where each net looks",
        "",
        "|gradient × input| of the predicted angular velocity per pixel, on test frames "
        "(`fusionnav saliency`). The color share of the total attribution depends on input scaling "
        "(near depth is small), so compare nets with one another.",
        "",
    ]
    for net in NETS:
        summary = saliency_report(out_dir / "runs" / net, figures / f"saliency-{net}", frames=frames)
        lines += [f"- {DISPLAY_NAMES[net]}: {describe(summary)} — [figure](figures/saliency-{net}/saliency.png)"]
    return [*lines, ""]


def dagger_markdown(result: dict, settings) -> list[str]:
    """The DAgger section: each round's net against the demonstrations-only net on the same worlds."""
    rows = result.get("rows", [])
    if not rows:
        return []
    name = DISPLAY_NAMES.get(result["net"], result["net"])
    lines = [
        "## Beyond the paper: DAgger",
        "",
        f"{name} retrained after each of {settings.rounds} DAgger round{'s' if settings.rounds > 1 else ''}: "
        f"{settings.episodes_per_round} episodes per "
        f"round driven by the previous round's net (the demonstrator's command executed instead with probability "
        f"{settings.beta:g}) and labelled by the demonstrator in the states the net reached. Every net drives the same "
        f"{rows[0]['trials']} known-family worlds with fused input. *Only this / only base* counts the worlds one of "
        "the two nets succeeded in and the other did not; McNemar's exact test asks whether that split could be "
        "chance. Each row is a single training run, so these p-values leave out how much training runs vary.",
        "",
        "| Network | train + val frames | success | 95% CI | only this / only base | McNemar p | paths |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        low, high = row["ci95"]
        versus = (
            f"{row['only_this']} / {row['only_base']} | {row['mcnemar_p']:.3f}" if "mcnemar_p" in row else "(base) | –"
        )
        lines.append(
            f"| {name}, {row['label']} | {row['frames']:,} | {row['successes']}/{row['trials']} | "
            f"{100 * low:.0f}–{100 * high:.0f}% | {versus} | [paths]({row['plot']}) |"
        )
    lines += ["", *[f"- round {k}: {line}" for k, line in enumerate(result.get("rounds", []), 1)], ""]
    return lines


def write_report(study) -> Path:
    out_dir, profile = study.out_dir, study.profile
    figures = out_dir / "figures"
    figures.mkdir(exist_ok=True)
    table1 = _stage(out_dir, "lr_search")
    table2 = _stage(out_dir, "evaluate")["rows"]
    table3 = _stage(out_dir, "ablate")["rows"]
    trained = _stage(out_dir, "train")
    dropout = _stage(out_dir, "train_dropout")
    cells = [{**c, "worlds": "profile"} for c in _stage(out_dir, "navigate")["cells"]]
    full_cells = (
        [{**c, "worlds": "full-length"} for c in _stage(out_dir, "navigate_full")["cells"]]
        if (out_dir / "stages" / "navigate_full.json").exists()
        else []
    )
    demonstrator_cells = (
        _stage(out_dir, "navigate_demonstrator")["cells"]
        if (out_dir / "stages" / "navigate_demonstrator.json").exists()
        else []
    )
    latency = json.loads((out_dir / "latency.json").read_text())
    record = _stage(out_dir, "record")
    plot_loss_curves(out_dir, figures / "loss_curves.png")
    plot_success_rates(cells, list(profile.trials.families), figures / "success_rates.png")

    paper_cells = [c for c in cells if "+" not in c["net"]]
    dropout_cells = [c for c in cells if "+" in c["net"]]
    known_fused = {c["net"]: c for c in paper_cells if c["family"] == "known" and c["modality"] == "fused"}
    best = max(known_fused.values(), key=lambda c: c["success_rate"]) if known_fused else None

    sizes = ", ".join(f"{DISPLAY_NAMES[n]} {trained[n]['trainable_parameters']:,}" for n in NETS)
    lines = [
        f"# fusionnav reproduction report — profile `{profile.name}`",
        "",
        "**All our numbers come from simulation** (MuJoCo worlds, a simulated D415, a scripted demonstrator), "
        "not from the paper's real robot and private dataset; the paper's numbers are printed beside ours "
        "for orientation, and equality is not expected.",
        "",
        f"Scale: {profile.description}. Model input {profile.nets.input_hw[0]}×{profile.nets.input_hw[1]}; "
        f"trainable parameters {sizes} (the paper's reference nets have 21,040,049 / 28,229,233 / ≈20.2 M at "
        f"90×160). Data: {record.get('episodes', '?')} demonstrations, {record.get('frames', '?')} frames at "
        f"{profile.record.camera_hw[0]}×{profile.record.camera_hw[1]} from a camera {profile.record.camera_height_m:g} m "
        f"up, tilted {profile.record.camera_pitch_deg:g}° down (trials use the same), known family, recorded in world seeds "
        f"{profile.record.seed_start:,}–{profile.record.seed_start + profile.record.episodes - 1:,}. One recording "
        "is one draw: at the quick scale another (`--set record.seed_start=N`) moved closed-loop success more "
        "than training seeds did.",
        "",
        f"Trial worlds: seeds from {profile.trials.seed_start:,}, the **{profile.trials.seed_block}** block "
        + (
            f"({HEADLINE_SEED_START:,} up), which no tuning of data, demonstrator or recipe ever used."
            if profile.trials.seed_block == "headline"
            else f"({TUNING_SEED_START:,}–{HEADLINE_SEED_START - 1:,}), the block recipes were tuned on: these figures are "
            "not a held-out result."
        )
        + f" No trial world was recorded for training (recording seeds stay below {TRIAL_SEED_START:,}).",
        "",
    ]
    if best is not None:
        verdict = "meets" if best["success_rate"] >= QUICK_TARGET else "does NOT meet"
        lines += [
            f"**Closed-loop headline:** best known-family success with fused input is {_display(best['net'])} at "
            f"{best['successes']}/{best['trials']} ({100 * best['success_rate']:.0f}%); this {verdict} the "
            f"{100 * QUICK_TARGET:.0f}% bar set for the quick profile. Per net (known, fused): "
            + "; ".join(
                f"{_display(n)} {100 * c['success_rate']:.0f}% ({_points_from_bar(c['success_rate'])})"
                for n, c in known_fused.items()
            )
            + ".",
            "",
        ]
    lines += [
        "## Table 1 — initial learning-rate grid search (final training loss after "
        f"{profile.train.lr_search_epochs} epoch{'s' if profile.train.lr_search_epochs != 1 else ''}; paper: 5)",
        "",
        table1_markdown(table1),
        "## Fig. 7 — loss curves",
        "",
        "![loss curves](figures/loss_curves.png)",
        "",
        "| Network | best epoch | epochs run | stopped early | best val loss | final LR | train time (s) |",
        "|---|---|---|---|---|---|---|",
        *[
            f"| {DISPLAY_NAMES[n]} | {t['best_epoch']} | {t['epochs_run']} | {t['stopped_early']} | "
            f"{t['best_val_loss']:.6f} | {t['final_lr']:.1e} | {t['train_seconds']} |"
            for n, t in trained.items()
        ],
        "",
        (
            "The nets keep their final epoch's weights (`train.keep_weights` last: on a small validation split the "
            "lowest validation loss comes early, and later epochs drive better; see the README's lever study), and "
            f"depth is encoded as {profile.train.depth_encoding}."
            if profile.train.keep_weights == "last"
            else "The nets keep the weights of their best epoch by validation loss, as in the paper; depth is "
            f"encoded as {profile.train.depth_encoding}."
        ),
        "",
        "## Table 2 — test-split metrics (fused input)",
        "",
        table2_markdown(table2, with_paper=True),
        "## Table 3 — single-modality training",
        "",
        table3_markdown(table3, with_paper=True),
        "## Closed-loop trials (cf. the paper's Fig. 8–10)",
        "",
        "A trial succeeds when the robot crosses the goal line with no collision before the time limit. "
        "Color-only and depth-only rows zero the other input at run time (a failed sensor), as the paper does. "
        "Intervals are Wilson 95% intervals. Each net is one training run: training seeds alone move a cell "
        "by several worlds (measure it with `scripts/seed_spread.py`, which trains each net with 3 seeds), so a "
        "gap between two nets smaller than that spread does not make one better.",
        "",
        success_markdown(paper_cells, with_paper=True),
        "![success rates](figures/success_rates.png)",
        "",
        "Path plots (top-down over the world map):",
        "",
        *[
            f"- {_display(c['net'])}, {c['modality']} input, {c['family']} family: [{c['plot']}]({c['plot']})"
            for c in paper_cells
        ],
        "",
        *full_length_markdown(full_cells, profile),
        "## Beyond the paper: modality dropout",
        "",
        f"The same nets trained with modality dropout p = {profile.train.modality_dropout} (one input zeroed "
        "at random per training sample). Offline test MAE ×10³ by input at evaluation time:",
        "",
        "| Network | fused | color only | depth only |",
        "|---|---|---|---|",
        *[
            f"| {DISPLAY_NAMES[n]} + dropout | "
            + " | ".join(f"{1e3 * d['offline'][m]['mae_radps']:.2f}" for m in MODALITIES)
            + " |"
            for n, d in dropout.items()
        ],
        "",
        success_markdown(dropout_cells, with_paper=False),
        *failures_markdown(cells + full_cells),
        *clearance_markdown(paper_cells + full_cells, demonstrator_cells),
        *(targets_markdown(cells + full_cells) if profile.name == "quick" else []),
        *(
            dagger_markdown(_stage(out_dir, "dagger"), profile.dagger)
            if (out_dir / "stages" / "dagger.json").exists()
            else []
        ),
        "## Control latency (raw frames → angular velocity, batch 1, this machine's CPU)",
        "",
        "| Network | parameters | p50 (ms) | p99 (ms) | frames | torch threads |",
        "|---|---|---|---|---|---|",
        *[
            f"| {DISPLAY_NAMES[n]} | {v['parameters']:,} | {v['p50_ms']:.2f} | {v['p99_ms']:.2f} | {v['frames']} | "
            f"{v['torch_threads']} |"
            for n, v in latency.items()
        ],
        "",
        "The paper's robot published a command about every 0.2 s (5 Hz) from a Jetson Nano.",
        "",
        *saliency_markdown(out_dir, figures),
        *stage_times_markdown(out_dir),
    ]
    path = out_dir / "report.md"
    tmp = path.with_name("report.md.tmp")
    tmp.write_text("\n".join(lines))
    tmp.replace(path)
    return path


def stage_times_markdown(out_dir: Path) -> list[str]:
    """Each finished stage's wall time (stages/<stage>.json), in the order the stages ran, and their total."""
    markers = sorted((out_dir / "stages").glob("*.json"), key=lambda p: p.stat().st_mtime)
    seconds = {p.stem: float(json.loads(p.read_text())["seconds"]) for p in markers}
    return [
        "## Stage times",
        "",
        "Wall time of each stage as it ran (a stage finished in an earlier invocation keeps its time; "
        "this report's own stage is timed after it is written). `train` trains the three nets and their "
        "modality-dropout twins side by side; `train_dropout` then scores the dropout nets offline.",
        "",
        "| stage | seconds | minutes |",
        "|---|---:|---:|",
        *[f"| {name} | {s:.1f} | {s / 60:.1f} |" for name, s in seconds.items()],
        f"| **total** | **{sum(seconds.values()):.1f}** | **{sum(seconds.values()) / 60:.1f}** |",
        "",
    ]
