"""Training one net by imitation: MSE on angular velocity, Adam, plateau LR schedule, early stop.

`train_model(TrainConfig(...))` is what `fusionnav train` and `fusionnav reproduce` call. The
run directory it fills is described in `fusionnav.train.checkpoint`. Rerunning with the same
output directory resumes an interrupted run from its last finished epoch (checkpoints/last.ckpt,
written atomically after every epoch) and does nothing for a finished one; a rerun that asks for
other settings than the run holds is refused, naming the first difference, unless `overwrite`
discards the run. Only how a run runs may change on a rerun (loader workers, memory or
streaming, threads, accelerator, progress bars, logger) and its maximum epochs. Data that fits in memory
is preprocessed once and trained from RAM (`TrainConfig.in_memory`, `fusionnav.train.loop`).
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from dataclasses import asdict, replace
from pathlib import Path

import lightning as L
import torch
from lightning.pytorch.callbacks import Callback, EarlyStopping, EMAWeightAveraging, ModelCheckpoint

from fusionnav.data.dataset import load_split
from fusionnav.data.transforms import InputConfig, check_modality
from fusionnav.errors import UserError
from fusionnav.models import build_model, count_trainable_parameters, make_config
from fusionnav.train.checkpoint import (
    EPOCHS_DIR,
    LAST_CHECKPOINT,
    WEIGHTS_FILE,
    clear_run,
    finished_epochs,
    save_weights,
)
from fusionnav.train.config import KEEP_WEIGHTS_CHOICES, TrainConfig
from fusionnav.train.curves import plot_loss_curve, write_loss_curve_csv
from fusionnav.train.loop import (
    holds_in_memory,
    imitation_module,
    make_loader,
    make_trainer,
    net_overrides,
    torch_threads,
    training_set,
    validation_set,
)
from fusionnav.train.lr_search import run_lr_search
from fusionnav.train.run_config import CONFIG_FILE, RunConfig

log = logging.getLogger("fusionnav.train")


class WeightEMA(EMAWeightAveraging):
    """An exponential moving average of the weights, updated after every step with `decay`:
    validation measures it, and the run keeps it (Lightning's EMAWeightAveraging).

    Averaged weights do not match averaged BatchNorm statistics (the nets drove into walls with
    them), so before each validation the averaged net's statistics are measured afresh on
    `bn_batches` training batches.
    """

    def __init__(self, decay: float, bn_batches: int = 32):
        super().__init__(decay=decay)
        self.bn_batches = bn_batches

    def averaged_net(self):
        """The averaged copy of the net (outside validation the module holds the current weights)."""
        return self._average_model.module.net

    def on_validation_epoch_start(self, trainer, pl_module):
        super().on_validation_epoch_start(trainer, pl_module)  # the module now holds the averaged weights
        if not trainer.sanity_checking and trainer.train_dataloader is not None:
            measure_batch_norm(pl_module.net, trainer.train_dataloader, self.bn_batches)


@torch.no_grad()
def measure_batch_norm(net, loader, batches: int) -> None:
    """Set every BatchNorm's running statistics to those of `net`'s own activations over the first
    `batches` batches of `loader` (torch.optim.swa_utils.update_bn, on a part of the loader)."""
    norms = [m for m in net.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    if not norms:
        return
    modes, momenta = [m.training for m in norms], [m.momentum for m in norms]
    for m in norms:
        m.reset_running_stats()
        m.momentum = None  # a cumulative average over the batches
        m.train()
    device = next(net.parameters()).device
    for k, batch in enumerate(loader):
        if k == batches:
            break
        net(batch[0].to(device), batch[1].to(device))
    for m, mode, momentum in zip(norms, modes, momenta):
        m.momentum = momentum
        m.train(mode)


class RunRecorder(Callback):
    """After each epoch: append the loss curve, and save the weights when validation improves
    (keep="best") or every epoch (keep="last"); with an `ema`, its averaged weights, which are
    also what validation measured."""

    def __init__(self, run_dir: Path, keep: str = "best", ema: WeightEMA | None = None, keep_epochs: int = 0):
        self.run_dir = run_dir
        self.keep = keep
        self.ema = ema
        self.keep_epochs = keep_epochs
        self.history: list[dict] = []
        self.best_val_loss = float("inf")
        self.best_epoch = -1

    def on_train_epoch_end(self, trainer, module):
        metrics = trainer.callback_metrics
        if "val_loss" not in metrics:
            return
        row = {
            "epoch": trainer.current_epoch + 1,
            "train_loss": float(metrics["train_loss"]),
            "val_loss": float(metrics["val_loss"]),
            "lr": trainer.optimizers[0].param_groups[0]["lr"],
        }
        self.history = [r for r in self.history if r["epoch"] < row["epoch"]] + [row]
        improved = row["val_loss"] < self.best_val_loss
        if improved:
            self.best_val_loss, self.best_epoch = row["val_loss"], row["epoch"]
        net = module.net if self.ema is None else self.ema.averaged_net()
        if improved or self.keep == "last":
            save_weights(net, self.run_dir / WEIGHTS_FILE)
        if self.keep_epochs:
            epochs = self.run_dir / EPOCHS_DIR
            epochs.mkdir(exist_ok=True)
            save_weights(net, epochs / f"epoch-{row['epoch']:02d}.safetensors")
            saved = sorted(epochs.glob("epoch-*.safetensors"), key=lambda p: int(p.stem.removeprefix("epoch-")))
            for old in saved[: -self.keep_epochs]:
                old.unlink()
        write_loss_curve_csv(self.history, self.run_dir / "loss_curve.csv")

    def state_dict(self):
        return {"history": self.history, "best_val_loss": self.best_val_loss, "best_epoch": self.best_epoch}

    def load_state_dict(self, state):
        self.history = state["history"]
        self.best_val_loss, self.best_epoch = state["best_val_loss"], state["best_epoch"]


def _validate(config: TrainConfig) -> None:
    check_modality(config.modality)
    if not config.data_dir:
        raise UserError("no dataset given; pass --data DATA (record one with 'fusionnav sim record')")
    if not config.out_dir:
        raise UserError("no run directory given; pass --out RUN")
    if config.batch_size < 1 or config.max_epochs < 1:
        raise UserError("batch size and epochs must be at least 1")
    if not (isinstance(config.lr, str) and config.lr == "auto") and not (
        isinstance(config.lr, float) and config.lr > 0
    ):
        raise UserError(f"learning rate must be a positive number or 'auto', got {config.lr!r}")
    if not (math.isfinite(config.view_ray_weight) and config.view_ray_weight >= 0):
        raise UserError(f"--view-ray-weight must be a finite number >= 0, got {config.view_ray_weight}")
    if not (math.isfinite(config.turn_weight_per_radps) and config.turn_weight_per_radps >= 0):
        raise UserError(f"--turn-weight must be a finite number >= 0, got {config.turn_weight_per_radps}")
    if config.keep_weights not in KEEP_WEIGHTS_CHOICES:
        raise UserError(f"keep_weights must be one of {', '.join(KEEP_WEIGHTS_CHOICES)}, got {config.keep_weights!r}")


# settings that say how a run runs, not what it trains: a resumed run may change them
HOW_TO_RUN = (
    "out_dir",
    "num_workers",
    "in_memory",
    "frame_cache",
    "threads",
    "accelerator",
    "progress",
    "logger",
    "max_epochs",
)
_DEFAULTS = asdict(TrainConfig())


def _plain(value):
    """`value` as config.json holds it (tuples as lists), for comparing."""
    return json.loads(json.dumps(value))


def setting_differences(previous: RunConfig, config: TrainConfig, input_config: InputConfig) -> list[str]:
    """'name: stored -> asked' for every setting in which `config` differs from the run `previous`
    (a setting the run's config.json predates counts as its default), data and input first."""
    differences = []
    if Path(previous.data.root).resolve() != Path(config.data_dir).resolve():
        differences.append(f"data: {previous.data.root} -> {Path(config.data_dir).resolve()}")
    stored_input, asked_input = _plain(previous.input.to_json()), _plain(input_config.to_json())
    differences += [f"{k}: {stored_input.get(k)} -> {v}" for k, v in asked_input.items() if stored_input.get(k) != v]
    stored = {**_DEFAULTS, **previous.training, "lr": previous.training.get("lr_requested", previous.lr)}
    for name, asked in asdict(config).items():
        if name in HOW_TO_RUN or name in asked_input or name == "data_dir":
            continue
        if name == "lr" and "lr_requested" not in previous.training:
            continue  # a run from before lr_requested was stored: its "auto" became a number
        if _plain(stored[name]) != _plain(asked):
            differences.append(f"{name}: {stored[name]!r} -> {asked!r}")
    return differences


def _previous_run(run_dir: Path, config: TrainConfig, input_config: InputConfig) -> RunConfig | None:
    """The run `run_dir` holds, checked against `config`; None when it holds none."""
    if not (run_dir / CONFIG_FILE).exists():
        return None
    try:
        previous = RunConfig.read(run_dir)
    except UserError as err:
        raise UserError(f"{err}; or rerun with --overwrite to train {run_dir} anew") from None
    if previous.model_name != config.model:
        raise UserError(
            f"{run_dir} already holds a {previous.model_name} run; use another --out for {config.model} "
            "(or --overwrite to replace it)"
        )
    differences = setting_differences(previous, config, input_config)
    if differences:
        more = f" (and {len(differences) - 1} more)" if len(differences) > 1 else ""
        raise UserError(
            f"{run_dir} holds a run trained with other settings ({differences[0]}{more}); rerun with its "
            "settings to resume it, use another --out, or pass --overwrite to discard it and train anew"
        )
    return previous


def train_model(config: TrainConfig, overwrite: bool = False) -> Path:
    """Train (or resume, or skip a finished) run and return its directory; with `overwrite`,
    first discard whatever run the directory holds."""
    _validate(config)
    run_dir = Path(config.out_dir)
    input_config = config.input_config()
    if overwrite:
        clear_run(run_dir)
    previous = _previous_run(run_dir, config, input_config)
    if previous is not None:
        if previous.complete:
            log.info(f"{run_dir}: training already finished (best val loss {previous.best_val_loss:.6g}); skipping")
            return run_dir
        split = previous.data.split
        lr = previous.lr
    else:
        split = load_split(config.data_dir, config.split_seed, config.val_fraction, config.test_fraction)
        lr = config.lr
    run_dir.mkdir(parents=True, exist_ok=True)
    if lr == "auto":
        lr = run_lr_search(config, run_dir / "lr_search", split=split).best_lr
        log.info(f"grid search picked initial learning rate {lr:g}")
    train_set, val_set = training_set(config, split, input_config), validation_set(config, split, input_config)
    model_config = make_config(config.model, input_hw=tuple(config.input_hw), **net_overrides(config, train_set))
    L.seed_everything(config.seed, verbose=False)
    net = build_model(model_config)
    in_memory = holds_in_memory(config.in_memory, [train_set, val_set])
    run_config = RunConfig.from_json(
        {
            "model": model_config.to_json(),
            "trainable_parameters": count_trainable_parameters(net),
            "input": input_config.to_json(),
            "modality": config.modality,
            "modality_dropout": config.modality_dropout,
            "mirror_augment": config.mirror_augment,
            "data": {
                "root": str(Path(config.data_dir).resolve()),
                "split": split,
                "split_seed": config.split_seed,
                "frames": {"train": len(train_set), "val": len(val_set)},
                "in_memory": in_memory,
            },
            "training": {**asdict(config), "lr": lr, "lr_requested": config.lr},
        }
    )
    run_config.write(run_dir)
    module = imitation_module(net, config, lr, train_set)
    ema = WeightEMA(decay=config.weight_ema) if config.weight_ema > 0 else None
    recorder = RunRecorder(run_dir, config.keep_weights, ema, config.keep_epochs)
    stopper = EarlyStopping(monitor="val_loss", mode="min", patience=config.early_stopping_patience)
    # the one "top" checkpoint without a monitor is the latest, written after every epoch (save_last
    # with save_top_k=0 would write it only when training ends, and a killed run would start over)
    last = ModelCheckpoint(
        dirpath=run_dir / "checkpoints",
        filename="last",
        monitor=None,
        save_top_k=1,
        save_on_train_epoch_end=True,
        enable_version_counter=False,
    )
    callbacks = [recorder, stopper, last] if ema is None else [ema, recorder, stopper, last]
    trainer = make_trainer(config, config.max_epochs, callbacks, run_dir, log_name="train")
    resume = run_dir / LAST_CHECKPOINT
    resumed_epochs = finished_epochs(run_dir)  # refuses a damaged checkpoint before any work
    if resumed_epochs:
        log.info(f"{run_dir}: resuming after {resumed_epochs} finished epoch(s)")
    started = time.perf_counter()
    with torch_threads(config.threads):
        trainer.fit(
            module,
            make_loader(
                train_set,
                config.batch_size,
                True,
                config.num_workers,
                config.seed,
                in_memory,
                config.progress,
                config.frame_cache,
            ),
            make_loader(
                val_set, config.batch_size, False, config.num_workers, 0, in_memory, config.progress, config.frame_cache
            ),
            ckpt_path=str(resume) if resumed_epochs else None,
            weights_only=True,
        )
    if trainer.interrupted:  # Lightning swallows Ctrl-C; the finished epochs are in last.ckpt
        raise KeyboardInterrupt
    if recorder.best_epoch < 0:
        raise UserError("training ran no full epoch; nothing was saved")
    run_config = replace(
        run_config,
        status="complete",
        best_epoch=recorder.best_epoch,
        best_val_loss=recorder.best_val_loss,
        epochs_run=len(recorder.history),
        stopped_early=bool(stopper.stopped_epoch),
        final_lr=recorder.history[-1]["lr"],
        train_seconds=round(time.perf_counter() - started, 1),
    )
    if config.view_ray_weight > 0:  # how well the last epoch's net predicts the rays (MSE of range fractions)
        run_config.view_ray_loss = {
            split: round(float(trainer.callback_metrics[f"{split}_ray_loss"]), 6) for split in ("train", "val")
        }
    plot_loss_curve(
        recorder.history,
        run_dir / "loss_curve.png",
        title=f"{config.model} ({config.modality})",
        best_epoch=recorder.best_epoch,
        loss_name="cross-entropy of the turn class" if net.output_units > 1 else "MSE loss (rad/s)$^2$",
    )
    run_config.write(run_dir)
    os.environ.pop("PL_GLOBAL_SEED", None)
    return run_dir
