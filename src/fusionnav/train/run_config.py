"""A run directory's `config.json`, typed: what was trained, on which data, how, and how it ended.

`RunConfig.read(run_dir)` and `RunConfig.write(run_dir)` are the only code that touches the file.
The input size lives once, in `input` (an `InputConfig`); files written before that also held it in
`model` and `training`, and read the same. Torch-free.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from fusionnav import checks
from fusionnav.atomic import write_json_atomic
from fusionnav.data.inputs import InputConfig
from fusionnav.errors import UserError

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"  # best weights (by validation loss)
STATUSES = ("training", "complete")
_INPUT_KEYS = ("input_hw", "max_depth_m", "depth_encoding", "depth_resize")  # in `input` only; older files repeat them


@dataclass
class RunData:
    """The dataset a run was trained on and its split by episode."""

    root: str
    split: dict[str, list[str]]  # {"train": [...], "val": [...], "test": [...]} episode names
    split_seed: int = 0
    frames: dict[str, int] = field(default_factory=dict)  # {"train": n, "val": n}
    in_memory: bool = False

    def episodes(self, split: str) -> list[str]:
        return list(self.split.get(split, []))


@dataclass
class RunConfig:
    model: dict  # the net's ModelConfig.to_json() without input_hw (see `model_json`)
    input: InputConfig
    data: RunData
    training: dict  # the TrainConfig it was started with (its input settings are in `input`), lr resolved
    modality: str = "fused"
    modality_dropout: float = 0.0
    mirror_augment: float = 0.0
    trainable_parameters: int = 0
    status: str = "training"  # "complete" once training finished
    best_epoch: int | None = None
    best_val_loss: float | None = None
    epochs_run: int | None = None
    stopped_early: bool | None = None
    final_lr: float | None = None
    train_seconds: float | None = None
    view_ray_loss: dict | None = None  # {"train": mse, "val": mse} when trained with view rays

    @property
    def model_name(self) -> str:
        return self.model["name"]

    @property
    def complete(self) -> bool:
        return self.status == "complete"

    @property
    def lr(self) -> float:
        return self.training["lr"]

    def model_json(self) -> dict:
        """The net's full config, for `fusionnav.models.config_from_json`."""
        return {**self.model, "input_hw": list(self.input.input_hw)}

    def to_json(self) -> dict:
        raw = {
            "status": self.status,
            "model": self.model,
            "trainable_parameters": self.trainable_parameters,
            "input": self.input.to_json(),
            "modality": self.modality,
            "modality_dropout": self.modality_dropout,
            "mirror_augment": self.mirror_augment,
            "data": asdict(self.data),
            "training": self.training,
        }
        results = {
            "best_epoch": self.best_epoch,
            "best_val_loss": self.best_val_loss,
            "epochs_run": self.epochs_run,
            "stopped_early": self.stopped_early,
            "final_lr": self.final_lr,
            "train_seconds": self.train_seconds,
            "view_ray_loss": self.view_ray_loss,
        }
        return {**raw, **{k: v for k, v in results.items() if v is not None}}

    @classmethod
    def from_json(cls, raw: dict) -> RunConfig:
        raw = dict(raw)
        model = {k: v for k, v in raw.pop("model").items() if k != "input_hw"}
        training = {k: v for k, v in raw.pop("training", {}).items() if k not in _INPUT_KEYS}
        data = {k: v for k, v in raw.pop("data", {}).items() if k in _DATA_FIELDS}
        rest = {k: v for k, v in raw.items() if k in _RESULT_FIELDS}
        return cls(
            model=model,
            input=InputConfig.from_json(raw["input"]),
            training=training,
            data=RunData(**{"root": "", "split": {}, **data}),
            **rest,
        )

    @classmethod
    def read(cls, run_dir: str | Path) -> RunConfig:
        """The config of a run directory; one UserError line when it is missing or unreadable."""
        run_dir = Path(run_dir)
        if not run_dir.is_dir():
            raise UserError(f"run directory {run_dir} does not exist; train one with 'fusionnav train'")
        path = run_dir / CONFIG_FILE
        if not path.exists():
            raise UserError(f"{run_dir} is not a fusionnav run (no {CONFIG_FILE}); train one with 'fusionnav train'")
        raw = checks.read_json(path, "run config")
        try:
            config = cls.from_json(raw)
            if not isinstance(config.model.get("name"), str) or not isinstance(config.training, dict):
                raise TypeError("model.name and training are missing")
            if config.status not in STATUSES:
                raise ValueError(f"status {config.status!r} is not one of {', '.join(STATUSES)}")
            if "lr" in config.training or config.complete:
                checks.number(config.training.get("lr"), "training.lr", low=0, low_open=True)
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            raise UserError(f"{path} is not a fusionnav run config ({err}); train the run again") from None
        except UserError as err:
            raise UserError(f"{path} is not a valid run config: {err}; train the run again") from None
        return config

    def check_finished(self, run_dir: str | Path) -> RunConfig:
        """This config of `run_dir`, if its training finished and left weights; one UserError line otherwise."""
        run_dir = Path(run_dir)
        if not self.complete:
            raise UserError(
                f"training of {run_dir} has not finished; rerun 'fusionnav train' with the same --out to resume it"
            )
        if not (run_dir / WEIGHTS_FILE).is_file():
            raise UserError(
                f"{run_dir} has no trained weights ({WEIGHTS_FILE}); its training has not finished an epoch"
            )
        return self

    def write(self, run_dir: str | Path) -> None:
        write_json_atomic(Path(run_dir) / CONFIG_FILE, self.to_json())


_DATA_FIELDS = {f.name for f in fields(RunData)}
_RESULT_FIELDS = {f.name for f in fields(RunConfig)} - {"model", "input", "data", "training"}


def weights_sha256(run_dir: str | Path) -> str:
    """The SHA-256 of a run's weights file: what an export of the run records, to tell whether it is still current."""
    digest = hashlib.sha256()
    with open(Path(run_dir) / WEIGHTS_FILE, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
