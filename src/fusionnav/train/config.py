"""Training settings, importable without torch or Lightning (the CLI parses them at start-up)."""

from __future__ import annotations

from dataclasses import dataclass, field

from fusionnav import paper

IN_MEMORY_CHOICES = ("auto", "on", "off")
KEEP_WEIGHTS_CHOICES = ("best", "last")


@dataclass
class TrainConfig:
    """Every knob of a training run. Defaults follow the paper where it says, else common practice."""

    model: str = "netemb"
    data_dir: str = ""
    out_dir: str = ""
    model_overrides: dict = field(default_factory=dict)  # e.g. {"trunk_channels": [8, 16, 32, 32]}
    input_hw: tuple[int, int] = (90, 160)
    max_depth_m: float = 6.0
    depth_encoding: str = (
        "depth"  # "depth" (depth / max, no reading = 0) or "nearness" (1 - depth / max); see data.transforms
    )
    modality: str = "fused"  # train on both inputs, or on one with the other zeroed (ablation)
    modality_dropout: float = 0.0  # probability of zeroing one input per sample (beyond the paper)
    mirror_augment: float = 0.0  # probability of mirroring a sample left-right, label negated (beyond the paper)
    lr: float | str = 1e-4  # a number, or "auto" for the paper's grid search first
    lr_grid: tuple[float, ...] = paper.LR_GRID
    lr_search_epochs: int = 5
    batch_size: int = 32
    max_epochs: int = 50
    plateau_factor: float = 0.2
    plateau_patience: int = 3
    early_stopping_patience: int = 5
    view_ray_weight: float = (
        0.0  # > 0: also predict the view rays from the last hidden layer (beyond the paper; sim data)
    )
    turn_weight_per_radps: float = 0.0  # > 0: training samples weigh 1 + this x |label| (sharp turns count more)
    keep_weights: str = "best"  # "best": the epoch with the lowest validation loss (the paper); "last": the final epoch
    weight_decay: float = 0.0
    seed: int = 0
    split_seed: int = 0
    val_fraction: float = 0.15
    test_fraction: float = 0.15
    num_workers: int = 2  # loader processes when streaming (none when the data is held in memory)
    in_memory: str = "auto"  # preprocess the frames once and train from RAM: "on", "off", or "auto" (when they fit)
    threads: int = 0  # torch threads for the training step; 0 = torch's default (all cores)
    accelerator: str = "auto"
    progress: bool = True
