"""The single-modality ablation (Table 3): retrain each net on color only and on depth only."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from fusionnav.evaluate.metrics import evaluate_run, table3_markdown, write_table
from fusionnav.train.trainer import TrainConfig, train_model


def run_ablation(base: TrainConfig, models: list[str], out_dir: str | Path,
                 modalities: tuple[str, ...] = ("color", "depth")) -> list[dict]:
    """Train and evaluate `models` x `modalities` under OUT/<model>-<modality>; write OUT/table3.{json,md}."""
    out_dir = Path(out_dir)
    rows = []
    for model in models:
        for modality in modalities:
            run_dir = out_dir / f"{model}-{modality}"
            print(f"ablation: {model} trained on {modality} only -> {run_dir}")
            train_model(replace(base, model=model, modality=modality, out_dir=str(run_dir)))
            rows.append(evaluate_run(run_dir, base.data_dir, progress=base.progress))
    write_table(rows, out_dir, "table3", table3_markdown(rows))
    return rows
