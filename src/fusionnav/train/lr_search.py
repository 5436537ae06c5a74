"""The paper's initial learning-rate grid search (Table 1).

Each rate trains a fresh net (same seed) for a few epochs with a constant rate; the rate with
the lowest final-epoch *training* loss wins, as in the paper. Results are saved per rate, so
an interrupted search resumes where it stopped. With `--logger`, each rate's epochs are logged
under OUT/logs/lr_RATE/.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import lightning as L

from fusionnav import checks
from fusionnav.atomic import write_json_atomic
from fusionnav.data.dataset import load_split
from fusionnav.errors import UserError
from fusionnav.models import build_model, make_config
from fusionnav.parallel import run_side_by_side
from fusionnav.train.config import TrainConfig
from fusionnav.train.loop import (
    holds_in_memory,
    imitation_module,
    make_loader,
    make_trainer,
    net_overrides,
    torch_threads,
    training_set,
)

log = logging.getLogger("fusionnav.train")


STATE_FILE = "lr_search.json"


def read_state(path: str | Path) -> dict:
    """A grid search's lr_search.json ({"model", "epochs", "train_loss_by_lr", and once chosen "best_lr"}), checked."""
    state = checks.read_json(path, "grid-search state")
    losses = state.get("train_loss_by_lr")
    if not isinstance(state.get("model"), str) or not isinstance(losses, dict):
        raise UserError(f"grid-search state {path} lacks its model or losses; delete it to search again")
    for lr, loss in losses.items():
        try:
            lr_value = float(lr)
        except ValueError:
            raise UserError(f"grid-search state {path} holds a rate {lr!r}; delete it to search again") from None
        checks.number(lr_value, f"{path}: a searched rate", low=0, low_open=True)
        if isinstance(loss, bool) or not isinstance(loss, (int, float)) or math.isnan(loss):
            raise UserError(f"grid-search state {path} holds a loss {loss!r} for lr {lr}; delete it to search again")
    if "best_lr" in state:
        checks.number(state["best_lr"], f"{path}: best_lr", low=0, low_open=True)
    return state


@dataclass
class LRSearchResult:
    train_loss_by_lr: dict[float, float]
    best_lr: float


def run_lr_search(
    config: TrainConfig, out_dir: str | Path, split: dict | None = None, processes: int = 1
) -> LRSearchResult:
    """Train `config.model` at each rate of `config.lr_grid`, `processes` rates at a time (each in
    its own process when more than 1; the losses are the same); write lr_search.{json,csv,md}."""
    out_dir = Path(out_dir)
    if not config.lr_grid or any(lr <= 0 for lr in config.lr_grid):
        raise UserError("the learning-rate grid must hold positive rates")
    if split is None:
        split = load_split(config.data_dir, config.split_seed, config.val_fraction, config.test_fraction)
    out_dir.mkdir(parents=True, exist_ok=True)
    state_path = out_dir / STATE_FILE
    done: dict[str, float] = {}
    if state_path.exists():
        previous = read_state(state_path)
        if previous["model"] != config.model:
            raise UserError(f"{out_dir} holds a grid search for {previous['model']}; use another --out")
        done = previous["train_loss_by_lr"]
    pending = [lr for lr in config.lr_grid if repr(lr) not in done]
    if processes > 1 and len(pending) > 1:
        log.info(
            f"[{config.model}] grid search: {len(pending)} rates, {processes} at a time, "
            f"{config.lr_search_epochs} epoch{'s' if config.lr_search_epochs != 1 else ''} each"
        )
    for (_, lr, _, _), loss in run_side_by_side(grid_loss, [(config, lr, split, out_dir) for lr in pending], processes):
        done[repr(lr)] = loss
        write_json_atomic(
            state_path, {"model": config.model, "epochs": config.lr_search_epochs, "train_loss_by_lr": done}
        )
    losses = {lr: done[repr(lr)] for lr in config.lr_grid}  # grid order, however the runs finished
    best_lr = min(losses, key=losses.get)
    write_lr_table(config.model, losses, best_lr, out_dir)
    return LRSearchResult(losses, best_lr)


def grid_loss(task: tuple[TrainConfig, float, dict, Path]) -> float:
    """The final-epoch training loss of a fresh net (the config's seed) trained at the constant rate
    `lr` for `config.lr_search_epochs` epochs; inf when it diverged. Task: (config, lr, split, out_dir)."""
    config, lr, split, out_dir = task
    log.info(
        f"[{config.model}] grid search {config.lr_grid.index(lr) + 1}/{len(config.lr_grid)}: lr {lr:g}, "
        f"{config.lr_search_epochs} epochs"
    )
    input_config = config.input_config()
    train_set = training_set(config, split, input_config)
    L.seed_everything(config.seed, verbose=False)
    net = build_model(make_config(config.model, input_hw=tuple(config.input_hw), **net_overrides(config, train_set)))
    module = imitation_module(net, config, lr, train_set, plateau_patience=-1)
    trainer = make_trainer(config, config.lr_search_epochs, [], out_dir, log_name=f"lr_{lr:g}")
    with torch_threads(config.threads):
        trainer.fit(
            module,
            make_loader(
                train_set,
                config.batch_size,
                True,
                config.num_workers,
                config.seed,
                holds_in_memory(config.in_memory, [train_set]),
                config.progress,
                config.frame_cache,
            ),
        )
    loss = float(trainer.callback_metrics["train_loss"])
    return loss if math.isfinite(loss) else float("inf")


def write_lr_table(model: str, losses: dict[float, float], best_lr: float, out_dir: Path) -> None:
    """One row of Table 1 as CSV and Markdown (the winner in bold)."""
    rates = sorted(losses)
    (out_dir / "lr_search.csv").write_text(
        "model,"
        + ",".join(f"{lr:g}" for lr in rates)
        + ",best_lr\n"
        + model
        + ","
        + ",".join(f"{losses[lr]:.6f}" for lr in rates)
        + f",{best_lr:g}\n"
    )
    cells = [f"**{losses[lr]:.6f}**" if lr == best_lr else f"{losses[lr]:.6f}" for lr in rates]
    (out_dir / "lr_search.md").write_text(
        "| Network / LR | "
        + " | ".join(f"{lr:.0e}" for lr in rates)
        + " |\n"
        + "|---" * (len(rates) + 1)
        + "|\n"
        + f"| {model} | "
        + " | ".join(cells)
        + " |\n"
    )
