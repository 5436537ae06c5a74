"""Offline metrics on a split (the paper's Table 2) and the single-modality tables (Table 3).

MAE, RMSE and MedAE are in rad/s (the tables print them x10^3, as the paper does); the Variance
Score is scikit-learn's explained variance.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from sklearn.metrics import explained_variance_score, mean_absolute_error, mean_squared_error, median_absolute_error
from tqdm import tqdm

from fusionnav import checks, paper
from fusionnav.atomic import write_json_atomic
from fusionnav.data.dataset import FrameDataset
from fusionnav.errors import UserError
from fusionnav.models.registry import DISPLAY_NAMES
from fusionnav.policy.torch_policy import TorchPolicy


def regression_metrics(true_radps: np.ndarray, predicted_radps: np.ndarray) -> dict:
    return {
        "mae_radps": float(mean_absolute_error(true_radps, predicted_radps)),
        "rmse_radps": float(np.sqrt(mean_squared_error(true_radps, predicted_radps))),
        "medae_radps": float(median_absolute_error(true_radps, predicted_radps)),
        "variance_score": float(explained_variance_score(true_radps, predicted_radps)),
        "frames": int(len(true_radps)),
    }


def predict_split(
    policy: TorchPolicy, dataset: FrameDataset, batch_size: int = 64, progress: bool = True
) -> np.ndarray:
    """The policy's angular velocity for every frame of `dataset`, batched, in dataset order."""
    loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=0)
    predictions = [
        policy.predict_tensors(color, depth).numpy()
        for color, depth, _ in tqdm(loader, desc="evaluating", unit="batch", disable=not progress, leave=False)
    ]
    return np.concatenate(predictions)


def evaluate_run(
    run_dir: str | Path,
    data_dir: str | Path | None = None,
    split: str = "test",
    modality: str | None = None,
    batch_size: int = 64,
    progress: bool = True,
) -> dict:
    """Metrics of a finished run on one split of its dataset (`data_dir`, or by default the one it was trained
    on); written to RUN/metrics[-MODALITY].{json,md}."""
    run_dir = Path(run_dir)
    policy = TorchPolicy.from_run(run_dir, modality)
    config = policy.run_config
    episodes = config.data.episodes(split)
    if not episodes:
        raise UserError(f"{run_dir} has no {split!r} split; choose train, val or test")
    data_dir = checks.dataset_of_run(data_dir, config.data.root, "evaluate")
    dataset = FrameDataset(data_dir, episodes, policy.input_config, policy.modality)
    predicted = predict_split(policy, dataset, batch_size, progress)
    if not np.isfinite(predicted).all():
        raise UserError(f"{run_dir} predicts non-finite angular velocities; the run is broken, retrain it")
    metrics = {
        "model": config.model_name,
        "trained_modality": config.modality,
        "input_modality": policy.modality,
        "split": split,
        **regression_metrics(dataset.angular_velocity_radps, predicted),
    }
    suffix = "" if policy.modality == config.modality and split == "test" else f"-{split}-{policy.modality}"
    write_json_atomic(run_dir / f"metrics{suffix}.json", metrics)
    (run_dir / f"metrics{suffix}.md").write_text(table2_markdown([metrics]))
    return metrics


def _cells(metrics: dict) -> list[str]:
    return [
        f"{1e3 * metrics['mae_radps']:.2f}",
        f"{1e3 * metrics['rmse_radps']:.2f}",
        f"{1e3 * metrics['medae_radps']:.2f}",
        f"{metrics['variance_score']:.2f}",
    ]


INPUT_TYPES = {"color": "Color Images", "depth": "Depth Images", "fused": "Color + Depth"}
METRIC_COLUMNS = ["MAE ×10³", "RMSE ×10³", "MedAE ×10³", "VS"]


def _metrics_table(rows: list[dict], lead_columns: list[str], lead_cells, paper_numbers) -> str:
    """A Markdown table: lead columns, our four metrics, and the paper's four where given."""
    columns = [*lead_columns, *METRIC_COLUMNS]
    if paper_numbers is not None:
        columns += [f"paper {name}" for name in METRIC_COLUMNS]
    header = "| " + " | ".join(columns) + " |"
    lines = [header, "|" + "---|" * (header.count("|") - 1)]
    for metrics in rows:
        cells = [*lead_cells(metrics), *_cells(metrics)]
        if paper_numbers is not None:
            reported = paper_numbers(metrics)
            cells += [f"{v:.2f}" for v in reported] if reported else ["–"] * 4
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _network(metrics: dict) -> str:
    return DISPLAY_NAMES.get(metrics["model"], metrics["model"])


def table2_markdown(rows: list[dict], with_paper: bool = False) -> str:
    """Table 2's layout: one row per network, MAE/RMSE/MedAE x10^3 and VS."""
    reported = (lambda m: paper.TABLE2.get(m["model"])) if with_paper else None
    return _metrics_table(rows, ["Network"], lambda m: [_network(m)], reported)


def table3_markdown(rows: list[dict], with_paper: bool = False) -> str:
    """Table 3's layout: network x input type (color-only / depth-only training)."""
    reported = (lambda m: paper.TABLE3.get((m["model"], m["trained_modality"]))) if with_paper else None
    return _metrics_table(
        rows, ["Network", "Input Type"], lambda m: [_network(m), INPUT_TYPES[m["trained_modality"]]], reported
    )


def write_table(rows: list[dict], out_dir: Path, stem: str, markdown: str) -> None:
    """A table as JSON (the numbers) and Markdown (for people)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out_dir / f"{stem}.json", {"rows": rows})
    (out_dir / f"{stem}.md").write_text(markdown)


def read_json(path: Path) -> dict:
    return json.loads(Path(path).read_text())
