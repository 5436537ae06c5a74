"""What a training run and the grid search share: the Lightning module, the trainer, the loaders.

A loader streams the dataset (frames read from the memory maps and preprocessed per sample in
loader processes, for data larger than RAM) or serves it from memory (preprocessed once, whole
batches gathered from tensors; `fusionnav.data.in_memory`). `--data-in-memory auto` picks memory
when the preprocessed frames fit comfortably (at most 4 GiB and a quarter of the memory available).

`--logger csv|tensorboard` adds one of Lightning's loggers, written after every epoch under
RUN/logs/NAME/version_N (a resumed run adds a version), so that a long run can be watched while it
trains: the losses, the learning rate and, for NetGated, the mean gate weights (`EpochLog`).
"""

from __future__ import annotations

import contextlib
import logging
import warnings
from pathlib import Path

import lightning as L
import numpy as np
import torch
import torch.nn.functional as F
from lightning.pytorch.callbacks import Callback, ModelCheckpoint, TQDMProgressBar
from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger
from lightning.pytorch.plugins.io import TorchCheckpointIO
from torch.utils.data import DataLoader

from fusionnav.atomic import atomic_path
from fusionnav.data.dataset import FrameDataset
from fusionnav.data.in_memory import EpochBatches, PreprocessedFrames, fits_in_memory, preprocessed_nbytes
from fusionnav.data.transforms import InputConfig
from fusionnav.errors import UserError
from fusionnav.models.nets import NetGated
from fusionnav.train.allocator import keep_freed_memory
from fusionnav.train.config import IN_MEMORY_CHOICES, MAX_TURN_CLASSES, TURN_CLASSES_FROM_DATA, TrainConfig


class ImitationModule(L.LightningModule):
    """The net plus its loss and optimizer; nothing else.

    The loss is the MSE on angular velocity, or, for a net with turn classes
    (`ModelConfig.turn_classes_radps`), the cross-entropy of the label's nearest class. With `view_ray_weight` > 0 a linear layer on the net's
    last hidden activations also predicts the frame's view rays (the free distance along each of
    `view_ray_count` rays in view, as a fraction of its range), and `view_ray_weight` times that MSE
    is added: the features the command is read from must then hold the geometry in view. The layer
    is used only in training; the saved weights are the net's. `train_loss` and `val_loss` stay the
    command's loss (what the grid search, the LR schedule and early stopping compare); the rays' MSE
    is logged as `train_ray_loss` and `val_ray_loss`.

    With `turn_weight_per_radps` = k > 0 the training loss weighs each sample by 1 + k |label|
    (label in rad/s), normalised by the batch's total weight, so that the rarer sharp turns count
    more than driving straight; validation stays the plain MSE.

    The metrics are logged for the callbacks (the run's recorder, early stopping, the LR schedule);
    `EpochLog` passes them on to a `--logger`. With one, NetGated's batch-mean gate weights are
    logged too, as `{train,val}_gate_{color,depth}` (their epoch means are the epoch's sample means).
    """

    def __init__(
        self,
        net: torch.nn.Module,
        lr: float,
        weight_decay: float = 0.0,
        plateau_factor: float = 0.2,
        plateau_patience: int = 3,
        view_ray_weight: float = 0.0,
        view_ray_count: int = 0,
        turn_weight_per_radps: float = 0.0,
        modality: str = "fused",
        lr_schedule: str = "plateau",
        turn_label_sigma_radps: float = 0.0,
    ):
        super().__init__()
        self.net = net
        self.modality = modality  # a single-modality net's other input is zero in every sample
        self.lr, self.weight_decay = lr, weight_decay
        self.plateau_factor, self.plateau_patience = plateau_factor, plateau_patience
        self.lr_schedule = lr_schedule
        self.view_ray_weight = view_ray_weight
        self.turn_weight_per_radps = turn_weight_per_radps
        self.turn_label_sigma_radps = turn_label_sigma_radps
        self.view_ray_head = torch.nn.Linear(net.head[-1].in_features, view_ray_count) if view_ray_weight > 0 else None

    def _forward(self, batch) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(the output layer's values (B, 1 or classes), view-ray MSE or None) of one batch."""
        color, depth = batch[:2]
        if self.modality == "color":  # the zeroed input as one image repeated: its trunk runs once (Trunk.forward)
            depth = torch.zeros_like(depth[:1]).expand_as(depth)
        elif self.modality == "depth":
            color = torch.zeros_like(color[:1]).expand_as(color)
        hidden = self.net.last_hidden(color, depth)
        ray_loss = None if self.view_ray_head is None else F.mse_loss(self.view_ray_head(hidden), batch[3])
        return self.net.head[-1](hidden), ray_loss

    def _sample_losses(self, outputs: torch.Tensor, angular_velocity: torch.Tensor) -> torch.Tensor:
        """Per-sample loss (B,): the squared error of the regression, or the cross-entropy of the
        nearest turn class (with `turn_label_sigma_radps` > 0, of a target that gives each rate the
        weight exp(-(rate - label)^2 / 2 sigma^2), normalised)."""
        if self.net.output_units == 1:
            return (outputs[:, 0] - angular_velocity) ** 2
        if self.turn_label_sigma_radps > 0:  # soft targets: nearby rates share the label's weight
            distance = self.net.turn_rates_radps[None, :] - angular_velocity[:, None]
            targets = torch.softmax(-0.5 * (distance / self.turn_label_sigma_radps) ** 2, dim=1)
            return F.cross_entropy(outputs, targets, reduction="none")
        return F.cross_entropy(outputs, self.net.turn_class_of(angular_velocity), reduction="none")

    def _losses(self, batch) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(command loss, view-ray MSE or None) of one batch."""
        outputs, ray_loss = self._forward(batch)
        return self._sample_losses(outputs, batch[2]).mean(), ray_loss

    def training_step(self, batch, batch_idx):
        outputs, ray_loss = self._forward(batch)
        angular_velocity = batch[2]
        sample_losses = self._sample_losses(outputs, angular_velocity)
        self.log(
            "train_loss",
            sample_losses.mean(),
            on_step=False,
            on_epoch=True,
            prog_bar=True,
            logger=False,
            batch_size=len(angular_velocity),
        )
        self._log_gates("train", len(angular_velocity))
        if self.turn_weight_per_radps > 0:
            weights = 1.0 + self.turn_weight_per_radps * angular_velocity.abs()
            loss = (weights * sample_losses).sum() / weights.sum()
        else:
            loss = sample_losses.mean()
        if ray_loss is None:
            return loss
        self.log(
            "train_ray_loss", ray_loss, on_step=False, on_epoch=True, logger=False, batch_size=len(angular_velocity)
        )
        return loss + self.view_ray_weight * ray_loss

    def validation_step(self, batch, batch_idx):
        command_loss, ray_loss = self._losses(batch)
        self.log("val_loss", command_loss, on_epoch=True, prog_bar=True, logger=False, batch_size=len(batch[2]))
        self._log_gates("val", len(batch[2]))
        if ray_loss is not None:
            self.log("val_ray_loss", ray_loss, on_epoch=True, logger=False, batch_size=len(batch[2]))

    def _log_gates(self, split: str, batch_size: int) -> None:
        """NetGated with a logger: the latest batch's mean [color, depth] gate weights."""
        if not isinstance(self.net, NetGated) or not self.loggers:
            return
        color, depth = self.net.last_gate_weights.mean(dim=0)
        for name, weight in (("color", color), ("depth", depth)):
            self.log(f"{split}_gate_{name}", weight, on_step=False, on_epoch=True, logger=False, batch_size=batch_size)

    def configure_optimizers(self):
        optimizer = torch.optim.Adam(self.parameters(), lr=self.lr, weight_decay=self.weight_decay)
        if self.plateau_patience < 0:  # the grid search: every rate held constant
            return optimizer
        if self.lr_schedule == "cosine":  # to 0 at the last step of max_epochs; early stopping may end it sooner
            steps = max(1, int(self.trainer.estimated_stepping_batches))
            scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=steps)
            return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}
        scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
            optimizer, mode="min", factor=self.plateau_factor, patience=self.plateau_patience
        )
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "monitor": "val_loss"}}


def training_set(config: TrainConfig, split: dict, input_config: InputConfig) -> FrameDataset:
    """The training split with the config's augmentation (and its view rays when the config trains on them)."""
    return FrameDataset(
        config.data_dir,
        split["train"],
        input_config,
        config.modality,
        config.modality_dropout,
        config.mirror_augment,
        view_rays=config.view_ray_weight > 0,
        color_jitter=config.color_jitter,
        color_shuffle=config.color_shuffle,
    )


def net_overrides(config: TrainConfig, train_set) -> dict:
    """The net's size overrides with the output layer's turn classes, if any (`--turn-classes`):
    given rates, or with "data" the distinct labels of the training split (and their negatives
    when mirroring negates labels)."""
    overrides = dict(config.model_overrides)
    rates = config.turn_classes
    if rates == TURN_CLASSES_FROM_DATA:
        labels = np.round(train_set.angular_velocity_radps.astype(np.float64), 4)
        if config.mirror_augment > 0:
            labels = np.concatenate([labels, -labels])
        rates = tuple(float(r) for r in np.unique(labels))
        if len(rates) > MAX_TURN_CLASSES:
            raise UserError(
                f"--turn-classes data: the training labels hold {len(rates)} distinct angular velocities (more "
                f"than {MAX_TURN_CLASSES}), so they are not a few discrete commands; give the rates "
                "(--turn-classes -0.5,0,0.5) or train the regression (--turn-classes none)"
            )
        if len(rates) < 2:
            raise UserError(
                "--turn-classes data: the training labels hold a single angular velocity; nothing to choose"
            )
    if not rates:
        return overrides
    if overrides.get("turn_classes_radps"):
        raise UserError("the turn classes were given twice (--turn-classes and --model-config); give them once")
    overrides["turn_classes_radps"] = list(rates)
    return overrides


def validation_set(config: TrainConfig, split: dict, input_config: InputConfig) -> FrameDataset:
    """The validation split, unaugmented (with view rays when the config trains on them)."""
    return FrameDataset(
        config.data_dir, split["val"], input_config, config.modality, view_rays=config.view_ray_weight > 0
    )


def imitation_module(
    net, config: TrainConfig, lr: float, train_set: FrameDataset, plateau_patience: int | None = None
) -> ImitationModule:
    """The Lightning module for `net` with the config's loss and optimizer settings."""
    rays = train_set.view_rays
    return ImitationModule(
        net,
        float(lr),
        config.weight_decay,
        config.plateau_factor,
        config.plateau_patience if plateau_patience is None else plateau_patience,
        config.view_ray_weight,
        rays.shape[1] if rays is not None else 0,
        config.turn_weight_per_radps,
        config.modality,
        config.lr_schedule,
        config.turn_label_sigma_radps,
    )


def quiet_lightning() -> None:
    """Keep Lightning's banner lines and advice warnings off the user's terminal."""
    for name in ("lightning.pytorch", "lightning.fabric", "lightning"):
        logging.getLogger(name).setLevel(logging.ERROR)
    warnings.filterwarnings("ignore", ".*does not have many workers.*")
    warnings.filterwarnings("ignore", ".*LeafSpec.*")
    warnings.filterwarnings("ignore", ".*tensorboardX.*")
    warnings.filterwarnings("ignore", ".*have no `val_dataloader`.*")
    warnings.filterwarnings("ignore", ".*exists and is not empty.*")  # a resumed run's checkpoints/
    warnings.filterwarnings("ignore", ".*smaller than the logging interval.*")  # --logger logs per epoch only


@contextlib.contextmanager
def torch_threads(threads: int):
    """Run the block with `threads` torch threads (0: leave as is). Small nets train fastest on one
    thread when other processes (loader workers, renderers) share the cores: a parallel op then
    waits for a descheduled thread at every layer."""
    previous = torch.get_num_threads()
    if threads > 0:
        torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def holds_in_memory(choice: str, datasets: list[FrameDataset]) -> bool:
    """`--data-in-memory`: 'on', 'off', or for 'auto' whether the datasets' preprocessed frames fit."""
    if choice not in IN_MEMORY_CHOICES:
        raise UserError(f"--data-in-memory takes {', '.join(IN_MEMORY_CHOICES)}, got {choice!r}")
    if choice == "auto":
        return fits_in_memory(sum(preprocessed_nbytes(d) for d in datasets))
    return choice == "on"


def make_loader(
    dataset: FrameDataset,
    batch_size: int,
    shuffle: bool,
    num_workers: int,
    seed: int = 0,
    in_memory: bool = False,
    progress: bool = False,
    frame_cache: str = "",
) -> DataLoader:
    """Batches of `dataset` with its augmentation, shuffled from `seed`: streamed through
    `num_workers` loader processes, or preprocessed once (or read from `frame_cache`) and served
    from memory."""
    if in_memory:
        return memory_loader(
            PreprocessedFrames.from_dataset(dataset, progress, frame_cache or None),
            batch_size,
            shuffle,
            seed,
            dataset.modality_dropout,
            dataset.mirror_probability,
            dataset.color_jitter,
            dataset.color_shuffle,
        )
    generator = torch.Generator().manual_seed(seed)
    return DataLoader(
        dataset,
        batch_size=batch_size,
        shuffle=shuffle,
        num_workers=num_workers,
        persistent_workers=num_workers > 0,
        generator=generator,
        drop_last=False,
    )


def memory_loader(
    frames: PreprocessedFrames,
    batch_size: int,
    shuffle: bool,
    seed: int = 0,
    modality_dropout: float = 0.0,
    mirror_probability: float = 0.0,
    color_jitter: float = 0.0,
    color_shuffle: float = 0.0,
) -> DataLoader:
    """Whole batches gathered from `frames` in this process (nothing to collate, no workers)."""
    batches = EpochBatches(
        len(frames), batch_size, shuffle, seed, modality_dropout, mirror_probability, color_jitter, color_shuffle
    )
    return DataLoader(frames, sampler=batches, batch_size=None)


class AtomicCheckpointIO(TorchCheckpointIO):
    """Lightning's checkpoint writer, written beside the target and renamed over it once complete,
    so a run killed while saving keeps the previous epoch's checkpoint whole."""

    def save_checkpoint(self, checkpoint, path, storage_options=None):
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            super().save_checkpoint(checkpoint, tmp, storage_options)


class EpochLog(Callback):
    """After each epoch, one row to the trainer's loggers at step = the epoch (from 1): the epoch's
    metrics (train_loss, val_loss, and the ray losses and gate weights where logged) and the
    learning rate it trained with."""

    def on_train_epoch_end(self, trainer, module):
        epoch = trainer.current_epoch + 1
        metrics = {name: float(value) for name, value in trainer.callback_metrics.items()}
        metrics.update(epoch=epoch, lr=trainer.optimizers[0].param_groups[0]["lr"])
        for logger in trainer.loggers:
            logger.log_metrics(metrics, step=epoch)
            logger.save()  # on disk now, for whoever watches the run


def epoch_logger(choice: str, run_dir: Path, name: str) -> CSVLogger | TensorBoardLogger | None:
    """The `--logger` choice writing under RUN/logs/NAME/version_N; None for 'none'."""
    if choice == "csv":
        return CSVLogger(run_dir / "logs", name=name)
    if choice == "tensorboard":
        return TensorBoardLogger(run_dir / "logs", name=name, default_hp_metric=False)
    return None


def make_trainer(config: TrainConfig, max_epochs: int, callbacks: list, run_dir: Path, log_name: str) -> L.Trainer:
    """A Lightning trainer with the config's accelerator, progress bars and logger (its files
    under RUN/logs/`log_name`). From here on the process keeps the memory its steps free
    (`fusionnav.train.allocator`)."""
    quiet_lightning()
    keep_freed_memory()
    if config.progress:
        callbacks = [*callbacks, TQDMProgressBar(leave=True)]
    logger = epoch_logger(config.logger, run_dir, log_name)
    if logger is not None:
        callbacks = [*callbacks, EpochLog()]
    checkpointing = any(isinstance(c, ModelCheckpoint) for c in callbacks)
    return L.Trainer(
        max_epochs=max_epochs,
        accelerator=config.accelerator,
        devices=1,
        logger=logger or False,
        callbacks=callbacks,
        enable_checkpointing=checkpointing,
        enable_progress_bar=config.progress,
        enable_model_summary=False,
        num_sanity_val_steps=0,
        default_root_dir=str(run_dir),
        deterministic=False,
        plugins=[AtomicCheckpointIO()],
    )
