"""The single-modality ablation (Table 3): retrain each net on color only and on depth only.

`ablate` is the one implementation: `fusionnav ablate` (through `run_ablation`) and the reproduce
pipeline's ablation stage both call it, each with its own training configs and way of training them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from fusionnav.evaluate.metrics import evaluate_run, table3_markdown, write_table
from fusionnav.train.trainer import TrainConfig, train_model

ABLATION_MODALITIES = ("color", "depth")


def _train_one_by_one(configs: list[TrainConfig]) -> None:
    for config in configs:
        print(f"ablation: {config.model} trained on {config.modality} only -> {config.out_dir}")
        train_model(config)


def ablate(
    configs: list[TrainConfig],
    table_dir: str | Path,
    train: Callable[[list[TrainConfig]], None] = _train_one_by_one,
    with_paper: bool = False,
    progress: bool | None = None,
) -> list[dict]:
    """Train the single-modality `configs` (finished runs are kept), evaluate each on its test split
    (with a progress bar unless `progress`, default each config's own, is False) and write
    TABLE_DIR/table3.{json,md}; returns the table's rows."""
    train(configs)
    rows = [
        evaluate_run(config.out_dir, config.data_dir, progress=config.progress if progress is None else progress)
        for config in configs
    ]
    write_table(rows, Path(table_dir), "table3", table3_markdown(rows, with_paper=with_paper))
    return rows


def run_ablation(
    base: TrainConfig, models: list[str], out_dir: str | Path, modalities: tuple[str, ...] = ABLATION_MODALITIES
) -> list[dict]:
    """Train and evaluate `models` x `modalities` under OUT/<model>-<modality>; write OUT/table3.{json,md}."""
    out_dir = Path(out_dir)
    configs = [
        replace(base, model=model, modality=modality, out_dir=str(out_dir / f"{model}-{modality}"))
        for model in models
        for modality in modalities
    ]
    return ablate(configs, out_dir)
