"""A run directory: trained weights (safetensors) and everything needed to rebuild the net.

RUN/
  config.json          # model config, input config, modality, data split, training settings
  model.safetensors    # best weights (by validation loss); no pickled code is ever loaded
  loss_curve.csv/.png  # per-epoch train/val loss and learning rate (like the paper's Fig. 7)
  checkpoints/last.ckpt  # Lightning state after the last finished epoch, for resuming an interrupted run
"""

from __future__ import annotations

import shutil
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from fusionnav.atomic import atomic_path
from fusionnav.data.transforms import InputConfig
from fusionnav.errors import UserError
from fusionnav.models import FusionNet, build_model, config_from_json
from fusionnav.train.run_config import CONFIG_FILE, WEIGHTS_FILE, RunConfig

LAST_CHECKPOINT = Path("checkpoints") / "last.ckpt"
EPOCHS_DIR = "epochs"  # with --keep-epochs N: epoch-NN.safetensors, the weights after each of the last N epochs
RUN_FILES = (CONFIG_FILE, WEIGHTS_FILE, "loss_curve.csv", "loss_curve.png", "checkpoints", "lr_search", EPOCHS_DIR)


def finished_epochs(run_dir: Path) -> int:
    """How many epochs the run's last checkpoint holds (0 without one); one UserError line when it
    cannot be read (truncated, corrupt, or holding more than tensors and plain data)."""
    path = run_dir / LAST_CHECKPOINT
    if not path.exists():
        return 0
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
        return int(checkpoint["epoch"]) + 1
    except Exception as err:  # torch.load raises many types for a damaged file
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise UserError(
            f"{path} is unreadable ({reason[:200]}); rerun with --overwrite to train {run_dir} anew"
        ) from None


def clear_run(run_dir: Path) -> None:
    """Remove what a training run wrote into `run_dir` (and only that)."""
    for name in RUN_FILES:
        path = run_dir / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        elif path.exists() or path.is_symlink():
            path.unlink()


def save_weights(model: torch.nn.Module, path: Path) -> None:
    with atomic_path(path) as tmp:
        try:
            save_file({k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}, str(tmp))
        except SafetensorError as err:  # safetensors reports a failed write (a full disk) as its own error
            raise UserError(f"cannot write {path} ({err}); free some space and rerun") from None


def load_run(run_dir: str | Path, expect_model: str | None = None) -> tuple[FusionNet, InputConfig, RunConfig]:
    """Rebuild the trained net of a run directory (eval mode, CPU), its input config and run config."""
    run_dir = Path(run_dir)
    config = RunConfig.read(run_dir)
    name = config.model_name
    if expect_model is not None and name != expect_model:
        raise UserError(f"{run_dir} holds a {name} run, not {expect_model}")
    config.check_finished(run_dir)
    weights = run_dir / WEIGHTS_FILE
    model = build_model(config_from_json(config.model_json()))
    try:
        state = load_file(str(weights))
    except Exception as err:  # safetensors raises its own error types for corrupt files
        raise UserError(f"{weights} is unreadable ({err})") from None
    try:
        model.load_state_dict(state)
    except RuntimeError as err:
        first = str(err).splitlines()[1].strip() if len(str(err).splitlines()) > 1 else str(err)
        raise UserError(f"{weights} does not fit the {name} net in {CONFIG_FILE} ({first})") from None
    model.eval()
    return model, config.input, config
