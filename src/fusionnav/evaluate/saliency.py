"""Per-modality saliency: where in the color and the depth image a trained net looks.

For each frame the attribution of every input pixel is |gradient x input| of the predicted
angular velocity (summed over color's three channels), so a pixel the net ignores, or one that
is zero (an invalid depth pixel, a masked modality), scores 0. The color share of a frame is the
color image's total attribution over both images' total: near 1 a net steers by color, near 0 by
depth. NetGated's gate weights, the net's own view of the same question, are reported beside it.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from fusionnav import checks
from fusionnav.errors import UserError
from fusionnav.policy.torch_policy import TorchPolicy


@dataclass
class FrameSaliency:
    episode: str
    index: int
    label_radps: float
    predicted_radps: float
    color_share: float  # of the total attribution, both images
    gate_color: float | None  # NetGated's weight of the color embedding; None for the other nets


def attributions(policy: TorchPolicy, color: np.ndarray, depth: np.ndarray, depth_scale_m: float):
    """(color map (h, w), depth map (h, w), predicted rad/s, gate weight of color or None) for one frame."""
    from fusionnav.data.transforms import preprocess

    color_t, depth_t = (
        t[None].clone().requires_grad_(True)
        for t in preprocess(color, depth, depth_scale_m, policy.input_config, policy.modality)
    )
    with torch.enable_grad():
        outputs = policy.model.outputs(color_t, depth_t)
        policy.model.saliency_score(outputs).sum().backward()
        predicted = policy.model.command(outputs.detach())
    color_map = (color_t.grad * color_t).abs().sum(dim=1)[0].detach().numpy()
    depth_map = (depth_t.grad * depth_t).abs()[0, 0].detach().numpy()
    gates = getattr(policy.model, "last_gate_weights", None)
    return color_map, depth_map, float(predicted.detach()[0]), None if gates is None else float(gates[0, 0])


def pick_frames(policy: TorchPolicy, data_dir: str | Path | None, count: int) -> list[tuple]:
    """`count` frames evenly spread over the run's test episodes: (episode, index, color, depth, scale, label)."""
    from fusionnav.data.episodes import list_episodes

    data = policy.run_config.data if policy.run_config else None
    root = checks.dataset_of_run(data_dir, data.root if data else None, "saliency")
    if count < 1:
        raise UserError(f"--frames must be >= 1, got {count}")
    episodes = list_episodes(root)
    test = set(data.episodes("test")) if data else set()
    chosen = [e for e in episodes if e.name in test] or episodes
    index = [(e, i) for e in chosen for i in range(len(e))]
    picks = np.linspace(0, len(index) - 1, num=min(count, len(index))).round().astype(int)
    return [
        (
            index[p][0].name,
            index[p][1],
            np.array(index[p][0].color[index[p][1]]),
            np.array(index[p][0].depth[index[p][1]]),
            index[p][0].meta.depth_scale_m,
            float(index[p][0].angular_velocity_radps[index[p][1]]),
        )
        for p in picks
    ]


def saliency_report(
    run_dir: str | Path,
    out_dir: str | Path,
    data_dir: str | Path | None = None,
    frames: int = 6,
    modality: str | None = None,
) -> dict:
    """Write OUT/saliency.png (one row per frame) and OUT/saliency.json; return the JSON's content."""
    policy = TorchPolicy.from_run(run_dir, modality)
    picked = pick_frames(policy, data_dir, frames)
    rows, per_frame = [], []
    for episode, i, color, depth, scale, label in picked:
        color_map, depth_map, predicted, gate = attributions(policy, color, depth, scale)
        total = float(color_map.sum() + depth_map.sum())
        share = float(color_map.sum()) / total if total > 0 else float("nan")
        per_frame.append(FrameSaliency(episode, i, label, predicted, share, gate))
        rows.append((color, depth, color_map, depth_map))
    shares = [f.color_share for f in per_frame if np.isfinite(f.color_share)]
    gates = [f.gate_color for f in per_frame if f.gate_color is not None]
    summary = {
        "run": str(run_dir),
        "model": policy.name,
        "modality": policy.modality,
        "mean_color_share": float(np.mean(shares)) if shares else None,
        "mean_gate_color": float(np.mean(gates)) if gates else None,
        "frames": [asdict(f) for f in per_frame],
    }
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    _plot(rows, per_frame, summary, out_dir / "saliency.png", policy.input_config.max_depth_m / picked[0][4])
    (out_dir / "saliency.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def describe(summary: dict) -> str:
    """'color 83 % / depth 17 % of the attribution[; the gate weighs color 0.49]'."""
    share, gate = summary["mean_color_share"], summary["mean_gate_color"]
    text = (
        "no attribution (the output does not depend on the inputs)"
        if share is None
        else (f"color {share:.0%} / depth {1 - share:.0%} of the attribution")
    )
    return text if gate is None else f"{text}; the gate weighs color {gate:.2f}"


def _plot(rows, per_frame: list[FrameSaliency], summary: dict, path: Path, depth_max_units: float) -> None:
    """One row per frame: color, its attribution, depth (black = invalid), its attribution."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(len(rows), 4, figsize=(12, 2.0 * len(rows) + 0.6), squeeze=False)
    for row, ((color, depth, color_map, depth_map), frame) in enumerate(zip(rows, per_frame)):
        scale = max(float(color_map.max()), float(depth_map.max()), 1e-12)  # one scale per row: shares are comparable
        panels = [
            (color, None, f"{frame.episode} #{frame.index}"),
            (color_map / scale, "magma", f"color attribution ({frame.color_share:.0%})"),
            (np.clip(depth / depth_max_units, 0, 1), "gray", "depth"),
            (depth_map / scale, "magma", f"depth attribution ({1 - frame.color_share:.0%})"),
        ]
        for ax, (image, cmap, title) in zip(axes[row], panels):
            ax.imshow(image, cmap=cmap, vmin=0 if cmap else None, vmax=1 if cmap else None, interpolation="nearest")
            ax.set_title(title, fontsize=8)
            ax.set_axis_off()
        axes[row][0].text(
            2,
            2,
            f"label {frame.label_radps:+.2f}, predicted {frame.predicted_radps:+.2f} rad/s",
            color="white",
            fontsize=7,
            va="top",
            bbox={"facecolor": "black", "alpha": 0.5, "pad": 1, "lw": 0},
        )
    figure.suptitle(
        f"{summary['model']} ({summary['modality']} input), |gradient x input| per pixel: {describe(summary)}",
        fontsize=10,
    )
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
