"""Training settings, importable without torch or Lightning (the CLI parses them at start-up)."""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass, field

from fusionnav import checks, paper
from fusionnav.data.inputs import DEPTH_ENCODINGS, DEPTH_RESIZES, InputConfig
from fusionnav.errors import UserError
from fusionnav.modalities import check_modality
from fusionnav.models.registry import check_model

IN_MEMORY_CHOICES = ("auto", "on", "off")
KEEP_WEIGHTS_CHOICES = ("best", "last")
ACCELERATORS = ("auto", "cpu", "gpu", "cuda", "mps")
TURN_CLASSES_FROM_DATA = "data"
MAX_TURN_CLASSES = 32  # "data" refuses labels with more distinct values (continuous ones want the regression)
LOGGER_CHOICES = ("none", "csv", "tensorboard")  # Lightning's CSVLogger and TensorBoardLogger
# "plateau": the paper's ReduceLROnPlateau on validation loss; "cosine": from the initial rate down to 0 by the
# last step of max_epochs, half a cosine, step by step (beyond the paper)
LR_SCHEDULES = ("plateau", "cosine")


def parse_turn_classes(text: str) -> tuple[float, ...] | str:
    """`--turn-classes` (and the profile setting train.turn_classes): "none" -> (), "data", or
    comma-separated rates in rad/s."""
    if text in ("none", TURN_CLASSES_FROM_DATA):
        return () if text == "none" else text
    try:
        return tuple(float(rate) for rate in text.split(","))
    except ValueError:
        raise ValueError(f"expected none, data or comma-separated rates in rad/s, got {text!r}") from None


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
        "depth"  # "depth" (depth / max, no reading = 0), "nearness", "inverse" or "floor"; see data.inputs
    )
    depth_resize: str = "nearest"  # "nearest" (one pixel per block) or "closest" (each block's closest reading)
    floor_cut_m: tuple[float, ...] = ()  # "floor" only: per input row, where the floor begins (data.inputs)
    modality: str = "fused"  # train on both inputs, or on one with the other zeroed (ablation)
    modality_dropout: float = 0.0  # probability of zeroing one input per sample (beyond the paper)
    mirror_augment: float = 0.0  # probability of mirroring a sample left-right, label negated (beyond the paper)
    color_jitter: float = 0.0  # > 0: random brightness and per-channel color gains per sample (beyond the paper)
    color_shuffle: float = 0.0  # probability of a random order of the color channels per sample (beyond the paper)
    lr: float | str = 1e-4  # a number, or "auto" for the paper's grid search first
    lr_grid: tuple[float, ...] = paper.LR_GRID
    lr_search_epochs: int = 5
    batch_size: int = 32
    max_epochs: int = 50
    lr_schedule: str = "plateau"  # one of LR_SCHEDULES
    plateau_factor: float = 0.2
    plateau_patience: int = 3
    early_stopping_patience: int = 5
    view_ray_weight: float = (
        0.0  # > 0: also predict the view rays from the last hidden layer (beyond the paper; sim data)
    )
    turn_weight_per_radps: float = 0.0  # > 0: training samples weigh 1 + this x |label| (sharp turns count more)
    # the net's output (beyond the paper): () one unit, regression (the paper's); rates in rad/s: one logit
    # per rate, cross-entropy, the most likely rate drives; "data": the training labels' distinct rates
    turn_classes: tuple[float, ...] | str = ()
    turn_label_sigma_radps: float = 0.0  # > 0: soft turn-class targets, a Gaussian of this width (beyond the paper)
    keep_weights: str = "best"  # "best": the epoch with the lowest validation loss (the paper); "last": the final epoch
    keep_epochs: int = 0  # > 0: also keep the weights of each of the last this many epochs in RUN/epochs/
    # > 0: validate and keep an exponential moving average of the weights, this decay per step (beyond the paper)
    weight_ema: float = 0.0
    weight_decay: float = 0.0
    seed: int = 0
    split_seed: int = 0
    val_fraction: float = 0.15
    test_fraction: float = 0.15
    num_workers: int = 2  # loader processes when streaming (none when the data is held in memory)
    in_memory: str = "auto"  # preprocess the frames once and train from RAM: "on", "off", or "auto" (when they fit)
    frame_cache: str = ""  # in memory: keep each episode's preprocessed frames in this directory for later runs
    threads: int = 0  # torch threads for the training step; 0 = torch's default (all cores)
    accelerator: str = "auto"
    progress: bool = True
    logger: str = "none"  # also log every epoch to RUN/logs: "csv" or "tensorboard" (fusionnav.train.loop)

    def input_config(self) -> InputConfig:
        """How this run's frames become inputs, as the run saves it."""
        return InputConfig(
            tuple(self.input_hw), self.max_depth_m, self.depth_encoding, self.depth_resize, tuple(self.floor_cut_m)
        )

    def validate(self) -> TrainConfig:
        """UserError naming the first setting no run could train with, before any data is read."""
        check_model(self.model)
        checks.sizes(self.input_hw, "the input size (--input-hw H W)", length=2)
        checks.number(self.max_depth_m, "--max-depth-m", low=0, low_open=True)
        checks.choice(self.depth_encoding, "--depth-encoding", DEPTH_ENCODINGS)
        checks.choice(self.depth_resize, "--depth-resize", DEPTH_RESIZES)
        self.input_config()  # refuses floor cuts that do not fit the input or the encoding
        check_modality(self.modality)
        checks.number(self.modality_dropout, "--modality-dropout", low=0, high=1, high_open=True)
        checks.number(self.mirror_augment, "--mirror", low=0, high=1)
        checks.number(self.color_jitter, "--color-jitter", low=0, high=1, high_open=True)
        checks.number(self.color_shuffle, "--color-shuffle", low=0, high=1)
        if self.lr != "auto":
            checks.number(self.lr, "--lr", low=0, low_open=True)
        if isinstance(self.lr_grid, (str, bytes)) or not self.lr_grid:
            raise UserError(f"--lr-grid must hold at least one rate, got {self.lr_grid!r}")
        for lr in self.lr_grid:
            checks.number(lr, "every rate of --lr-grid", low=0, low_open=True)
        checks.count(self.lr_search_epochs, "--lr-search-epochs")
        checks.count(self.batch_size, "--batch-size")
        checks.count(self.max_epochs, "--epochs")
        checks.choice(self.lr_schedule, "--lr-schedule", LR_SCHEDULES)
        checks.number(self.plateau_factor, "--plateau-factor", low=0, high=1, low_open=True, high_open=True)
        checks.count(self.plateau_patience, "--plateau-patience", minimum=0)
        checks.count(self.early_stopping_patience, "--early-stopping-patience", minimum=0)
        checks.number(self.view_ray_weight, "--view-ray-weight", low=0)
        checks.number(self.turn_weight_per_radps, "--turn-weight", low=0)
        if self.turn_classes != TURN_CLASSES_FROM_DATA:
            checks.turn_classes(self.turn_classes, "--turn-classes")
        checks.number(self.turn_label_sigma_radps, "--turn-label-sigma", low=0)
        checks.choice(self.keep_weights, "--keep", KEEP_WEIGHTS_CHOICES)
        checks.count(self.keep_epochs, "--keep-epochs", minimum=0)
        checks.number(self.weight_decay, "--weight-decay", low=0)
        checks.number(self.weight_ema, "--weight-ema", low=0, high=1, high_open=True)
        checks.number(self.seed, "--seed", low=0, high=2**32 - 1, integer=True)
        checks.number(self.split_seed, "--split-seed", low=0, high=2**32 - 1, integer=True)
        checks.number(self.val_fraction, "--val-fraction", low=0, high=1, low_open=True, high_open=True)
        checks.number(self.test_fraction, "--test-fraction", low=0, high=1, low_open=True, high_open=True)
        if self.val_fraction + self.test_fraction >= 1:
            raise UserError(
                f"--val-fraction and --test-fraction must sum to less than 1, got {self.val_fraction:g} "
                f"and {self.test_fraction:g}"
            )
        checks.count(self.num_workers, "--loader-workers", minimum=0)
        checks.choice(self.in_memory, "--data-in-memory", IN_MEMORY_CHOICES)
        checks.count(self.threads, "--threads", minimum=0)
        checks.choice(self.accelerator, "--accelerator", ACCELERATORS)
        checks.choice(self.logger, "--logger", LOGGER_CHOICES)
        if self.logger == "tensorboard" and importlib.util.find_spec("tensorboard") is None:
            raise ModuleNotFoundError("tensorboard is not installed", name="tensorboard")  # the CLI names its extra
        if not isinstance(self.model_overrides, dict):
            raise UserError(f"--model-config must be a JSON object, got {self.model_overrides!r}")
        from fusionnav.models.build import make_config  # torch: only a run that trains checks its net's sizes

        make_config(self.model, input_hw=tuple(self.input_hw), **self.model_overrides)
        if self.accelerator in ("gpu", "cuda"):
            import torch

            if not torch.cuda.is_available():
                raise UserError(
                    f"--accelerator {self.accelerator} needs a CUDA GPU, and torch sees none; use cpu or auto"
                )
        return self
