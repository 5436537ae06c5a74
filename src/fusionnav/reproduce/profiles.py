"""The study's scale, in one readable place: `tiny` (tests), `quick` (2-core CPU, < 30 min), `paper`.

Every value can be overridden from the command line with `--set SECTION.FIELD=VALUE`, e.g.
`--set train.max_epochs=10 --set trials.per_cell=20 --set record.episodes=80`.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields, replace

from fusionnav import checks
from fusionnav.data.inputs import DEPTH_ENCODINGS, DEPTH_RESIZES
from fusionnav.errors import UserError
from fusionnav.export.trial_policy import BACKENDS
from fusionnav.modalities import MODALITIES, check_modality
from fusionnav.models.registry import MODEL_NAMES as NETS
from fusionnav.sim.camera import HEIGHT_RANGE_M, PITCH_DOWN_RANGE_DEG, CameraParams
from fusionnav.sim.demonstrator import WALKER_MODES, DemonstratorParams
from fusionnav.sim.seeds import DAGGER_SEED_START, HEADLINE_SEED_START, check_trial_seeds, seed_block
from fusionnav.sim.world import ROUTE_SETTINGS
from fusionnav.sim.world_params import FAMILIES, check_family, world_params
from fusionnav.train.config import KEEP_WEIGHTS_CHOICES


@dataclass(frozen=True)
class RecordSettings:
    episodes: int = 60  # demonstrations in the known family
    seed_start: int = 0  # world seeds seed_start .. seed_start + episodes - 1
    camera_hw: tuple[int, int] = (90, 160)  # rendered color + depth resolution (16:9 like a D415 mode)
    camera_pitch_deg: float = CameraParams.pitch_down_deg  # the camera's tilt below the horizon, recording and trials
    camera_height_m: float = CameraParams.height_m  # the lens's height above the floor, likewise
    noise_injection: float = 0.04  # chance per step that the demonstrator starts a perturbation (recovery data)
    obstacle_shadow_m: float = 0.0  # the demonstrator swings back only once an obstacle is this far behind
    obstacle_berth_m: float = 0.0  # the demonstrator's route sees obstacle footprints this much larger
    person_berth_m: float = 0.0  # and people's this much larger again
    approach_m: float = 0.0  # the demonstrator is on its passing line this far before each obstacle and walker
    walker_approach_m: float = 0.0  # and at least this far before each walker
    walkers: str = "strip"  # how the demonstrator sees walkers: "strip" (their whole sweep) or "seen" (where they are)
    workers: int = 2

    def demonstrator(self) -> DemonstratorParams:
        """The demonstrator that records the study's data (and, noise off, labels its DAgger rounds)."""
        route = {name: getattr(self, name) for name in ROUTE_SETTINGS}
        return DemonstratorParams(noise_probability=self.noise_injection, walkers=self.walkers, **route)


@dataclass(frozen=True)
class NetSettings:
    input_hw: tuple[int, int] = (90, 160)
    sizes: dict = field(default_factory=dict)  # ModelConfig overrides shared by the three nets
    netconemb_fusion_dims: tuple[int, ...] = (2048,)


@dataclass(frozen=True)
class TrainSettings:
    batch_size: int = 32
    max_epochs: int = 50
    lr_grid: tuple[float, ...] = (1e-6, 3e-6, 3e-5, 1e-4, 3e-4)
    lr_search_epochs: int = 5
    lr_schedule: str = "plateau"  # "plateau" (the paper's) or "cosine" (train --lr-schedule)
    plateau_patience: int = 3
    early_stopping_patience: int = 5
    keep_weights: str = "best"  # "best" (lowest validation loss, the paper's) or "last" (the final epoch)
    depth_encoding: str = "depth"  # "depth" (depth / max, the paper's), "nearness", "inverse" or "floor" (data.inputs)
    depth_resize: str = "nearest"  # "nearest" or "closest" (each block's closest reading; train --depth-resize)
    view_ray_weight: float = (
        0.0  # > 0: the view rays as an auxiliary target (beyond the paper; train --view-ray-weight)
    )
    turn_weight_per_radps: float = 0.0  # > 0: samples weigh 1 + this x |label| (beyond the paper; train --turn-weight)
    turn_classes: str = (
        "none"  # the nets' output layer: "none" (regression, the paper's), "data" or rates (train --turn-classes)
    )
    turn_label_sigma_radps: float = 0.0  # > 0: soft turn-class targets (train --turn-label-sigma)
    modality_dropout: float = 0.3  # for the "beyond the paper" nets
    mirror_augment: float = 0.0  # probability of a left-right mirrored sample, label negated
    color_jitter: float = 0.0  # > 0: random brightness and per-channel color gains (train --color-jitter)
    color_shuffle: float = 0.0  # probability of a random color channel order per sample (train --color-shuffle)
    weight_ema: float = 0.0  # > 0: keep an exponential moving average of the weights (train --weight-ema)
    workers: int = 1  # loader processes
    threads: int = 1  # torch threads per training step
    parallel: int = 2  # training runs side by side, each in its own process (results are the same)


@dataclass(frozen=True)
class TrialSettings:
    per_cell: int = 50  # closed-loop trials per net x modality x family
    seed_start: int = HEADLINE_SEED_START  # the block no tuning ever used (tuning: 1,000,000-1,999,999)
    families: tuple[str, ...] = FAMILIES
    modalities: tuple[str, ...] = MODALITIES
    dropout_modalities: tuple[str, ...] = ("depth",)  # inputs the modality-dropout nets are driven with
    full_length_trials: int = 30  # per net and family, fused, in the family's default (full-length) worlds; 0 skips
    backend: str = "auto"  # "auto": ONNX Runtime when installed (the graph `export` writes), or "onnx" or "torch"
    workers: int = 2

    def validate(self) -> None:
        checks.count(self.workers, "trials.workers")
        if self.backend not in BACKENDS:
            raise UserError(f"trials.backend must be one of {', '.join(BACKENDS)}, got {self.backend!r}")
        if self.per_cell < 1 or self.full_length_trials < 0:
            raise UserError(
                f"trials.per_cell must be >= 1 and trials.full_length_trials >= 0, "
                f"got {self.per_cell} and {self.full_length_trials}"
            )
        check_trial_seeds(self.seed_start, self.per_cell)
        for family in self.families:
            check_family(family)
        for modality in (*self.modalities, *self.dropout_modalities):
            check_modality(modality)

    @property
    def seed_block(self) -> str:
        return seed_block(self.seed_start)


@dataclass(frozen=True)
class DaggerSettings:
    """Beyond the paper: DAgger rounds for one net, compared in closed loop on the same worlds."""

    net: str = "netemb"
    rounds: int = 2  # 0 skips the stage
    episodes_per_round: int = 10  # driven by the previous round's net, labelled by the demonstrator
    beta: float = 0.3  # chance per step that the demonstrator's command is executed instead
    seed_start: int = DAGGER_SEED_START  # DAgger world seeds: below the trials', above the demonstrations'
    trials: int = 40  # known-family fused trials for the base net and each round, from trials.seed_start


@dataclass(frozen=True)
class Profile:
    name: str
    description: str
    record: RecordSettings = RecordSettings()
    nets: NetSettings = NetSettings()
    train: TrainSettings = TrainSettings()
    trials: TrialSettings = TrialSettings()
    dagger: DaggerSettings = DaggerSettings()
    worlds: dict = field(default_factory=dict)  # per family WorldParams overrides, used by recording and trials
    latency_frames: int = 50

    def to_json(self) -> dict:
        return asdict(self)

    def validate(self) -> None:
        """UserError on settings that no study could run with, before anything is recorded or trained."""
        self.trials.validate()
        checks.sizes(self.record.camera_hw, "record.camera_hw", length=2)
        checks.number(self.record.camera_pitch_deg, "record.camera_pitch_deg", *PITCH_DOWN_RANGE_DEG)
        checks.number(self.record.camera_height_m, "record.camera_height_m", *HEIGHT_RANGE_M)
        checks.number(self.record.noise_injection, "record.noise_injection", low=0, high=1)
        checks.number(self.record.obstacle_shadow_m, "record.obstacle_shadow_m", low=0)
        checks.number(self.record.obstacle_berth_m, "record.obstacle_berth_m", low=0)
        checks.number(self.record.person_berth_m, "record.person_berth_m", low=0)
        checks.number(self.record.approach_m, "record.approach_m", low=0)
        checks.number(self.record.walker_approach_m, "record.walker_approach_m", low=0)
        checks.choice(self.record.walkers, "record.walkers", WALKER_MODES)
        checks.count(self.record.workers, "record.workers")
        checks.count(self.record.seed_start, "record.seed_start", minimum=0)
        checks.sizes(self.nets.input_hw, "nets.input_hw", length=2)
        checks.sizes(self.nets.netconemb_fusion_dims, "nets.netconemb_fusion_dims")
        checks.count(self.train.parallel, "train.parallel")
        checks.number(self.train.color_jitter, "train.color_jitter", low=0, high=1, high_open=True)
        checks.number(self.train.color_shuffle, "train.color_shuffle", low=0, high=1)
        checks.number(self.train.weight_ema, "train.weight_ema", low=0, high=1, high_open=True)
        checks.number(self.train.turn_label_sigma_radps, "train.turn_label_sigma_radps", low=0)
        checks.count(self.latency_frames, "latency_frames")
        checks.number(self.dagger.beta, "dagger.beta", low=0, high=1)
        if not isinstance(self.worlds, dict):
            raise UserError(f"worlds must be a JSON object of family -> world parameters, got {self.worlds!r}")
        for family, overrides in self.worlds.items():
            if not isinstance(overrides, dict):
                raise UserError(f"worlds.{family} must be a JSON object of world parameters, got {overrides!r}")
            world_params(family, overrides)
        if self.record.episodes < 3:
            raise UserError(
                f"record.episodes must be >= 3 (a train/val/test split by episode), got {self.record.episodes}"
            )
        if self.train.keep_weights not in KEEP_WEIGHTS_CHOICES:
            raise UserError(
                f"train.keep_weights must be one of {', '.join(KEEP_WEIGHTS_CHOICES)}, got {self.train.keep_weights!r}"
            )
        if not (math.isfinite(self.train.view_ray_weight) and self.train.view_ray_weight >= 0):
            raise UserError(f"train.view_ray_weight must be a finite number >= 0, got {self.train.view_ray_weight}")
        if not (math.isfinite(self.train.turn_weight_per_radps) and self.train.turn_weight_per_radps >= 0):
            raise UserError(
                f"train.turn_weight_per_radps must be a finite number >= 0, got {self.train.turn_weight_per_radps}"
            )
        checks.choice(self.train.depth_resize, "train.depth_resize", DEPTH_RESIZES)
        if self.train.depth_encoding not in DEPTH_ENCODINGS:
            raise UserError(
                f"train.depth_encoding must be one of {', '.join(DEPTH_ENCODINGS)}, got {self.train.depth_encoding!r}"
            )
        if self.dagger.net not in NETS:
            raise UserError(f"dagger.net must be one of {', '.join(NETS)}, got {self.dagger.net!r}")
        if self.dagger.rounds < 0 or (
            self.dagger.rounds and (self.dagger.episodes_per_round < 1 or self.dagger.trials < 1)
        ):
            raise UserError("dagger.rounds must be >= 0, and with rounds, episodes_per_round and trials >= 1")


_SHORT_WORLDS = {
    "known": {"length_m": [5.0, 7.0], "turns": [0, 1]},
    "unknown": {"length_m": [5.0, 7.0], "turns": [1, 1]},
}
_SMALL_NETS = NetSettings(
    input_hw=(45, 80),
    sizes={"trunk_channels": [8, 16, 32, 32], "embed_dim": 128, "head_dims": [64, 32]},
    netconemb_fusion_dims=(256,),
)

PROFILES: dict[str, Profile] = {
    "paper": Profile(
        name="paper",
        description="the paper's input size (90x160) and reference nets, a data set of the paper's scale "
        "(~3,500 frames at 424x240, ≈1.8 GB like the paper's 1.745 GB), 50 trials per cell; for a GPU",
        record=RecordSettings(episodes=120, camera_hw=(240, 424)),
        nets=NetSettings(),
        train=TrainSettings(parallel=1),  # one GPU: one run at a time
        trials=TrialSettings(),
        dagger=DaggerSettings(episodes_per_round=30, trials=100),
    ),
    "quick": Profile(
        name="quick",
        description="reduced scale for a 2-core CPU in under 30 minutes: 45x80 input, nets at 1/4 width "
        "with 128-unit embeddings, 60 demonstrations in 5-7 m worlds from a camera tilted 15° down, left-right "
        "mirroring, color jitter, 10 epochs keeping the last, turn classes, 50 trials per cell (30 per net and "
        "family in full-length worlds)",
        # the camera tilted 15° down, not the simulated D415's 10° (the lever study's `cls_pitch15`, README):
        # an obstacle's base stays in view for longer as the robot passes it
        record=RecordSettings(episodes=60, camera_hw=(90, 160), camera_pitch_deg=15.0),
        worlds=_SHORT_WORLDS,
        nets=_SMALL_NETS,
        # the lever study's `cls_cjit09` (README): `cls60_e10` (10 epochs with no early stop or LR drop within
        # them, the last epoch's weights, nearness depth, one logit per demonstrator rate) with color jitter 0.9
        train=TrainSettings(
            batch_size=64,
            max_epochs=10,
            lr_grid=(3e-5, 1e-4, 3e-4),  # the paper's three highest rates: the lower two never won at this scale
            lr_search_epochs=1,
            plateau_patience=15,
            early_stopping_patience=15,
            keep_weights="last",
            depth_encoding="nearness",
            turn_classes="data",
            mirror_augment=0.5,
            color_jitter=0.9,
        ),
        trials=TrialSettings(per_cell=50, full_length_trials=30),
        dagger=DaggerSettings(rounds=1, trials=50),
    ),
    "tiny": Profile(
        name="tiny",
        description="a smoke-test scale for the test suite: a few episodes, a few epochs, 1 trial per cell",
        record=RecordSettings(episodes=4, camera_hw=(36, 64)),
        worlds={
            "known": {"length_m": [3.6, 4.0], "turns": [0, 0]},
            "unknown": {"length_m": [5.0, 5.2], "turns": [1, 1]},
        },
        nets=NetSettings(
            input_hw=(36, 64),
            sizes={"trunk_channels": [4, 8, 8, 8], "embed_dim": 16, "head_dims": [16, 8]},
            netconemb_fusion_dims=(16,),
        ),
        train=TrainSettings(
            batch_size=32,
            max_epochs=2,
            lr_grid=(1e-4, 1e-3),
            lr_search_epochs=1,
            plateau_patience=1,
            early_stopping_patience=2,
            workers=0,
        ),
        # torch: the tiny nets run fast eagerly, and an ONNX export per net would take longer than its trials
        trials=TrialSettings(per_cell=1, full_length_trials=1, backend="torch", workers=2),
        dagger=DaggerSettings(rounds=1, episodes_per_round=2, trials=2),
        latency_frames=5,
    ),
}


def _json_or_text(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text.strip()


def _coerce(text: str, current):
    """A CLI string in the type of the field's current value: numbers, JSON, or comma lists."""
    try:
        if isinstance(current, bool):
            return text.lower() in ("1", "true", "yes")
        if isinstance(current, (int, float)):
            return type(current)(text)
    except ValueError:
        raise UserError(f"cannot read {text!r} as a number like {current!r}") from None
    if isinstance(current, dict):
        value = _json_or_text(text)
        if not isinstance(value, dict):
            raise UserError(f"expected a JSON object like {json.dumps(current)}, got {text!r}")
        return value
    if isinstance(current, (tuple, list)):
        value = _json_or_text(text)
        items = value if isinstance(value, list) else [_json_or_text(x) for x in text.split(",")]
        kinds = {type(x) for x in current} or {type(x) for x in items}
        if float in kinds:
            kinds.add(int)  # 1 is a fine rate where 1e-4 is expected
        wrong = [x for x in items if type(x) not in kinds]
        if wrong:
            wanted = " or ".join(sorted(k.__name__ for k in kinds))
            raise UserError(f"expected a list of {wanted} like {','.join(map(str, current))}, got {text!r}")
        items = [float(x) if float in kinds and isinstance(x, int) else x for x in items]
        return tuple(items) if isinstance(current, tuple) else items
    return text


def resolve_profile(name: str, settings: list[str] | None = None) -> Profile:
    """The named profile with `SECTION.FIELD=VALUE` overrides applied."""
    if name not in PROFILES:
        raise UserError(f"unknown profile {name!r}; choose one of {', '.join(PROFILES)}")
    profile = PROFILES[name]
    for item in settings or []:
        key, sep, text = item.partition("=")
        if not sep:
            raise UserError(f"--set takes SECTION.FIELD=VALUE, got {item!r}")
        section_name, dot, field_name = key.partition(".")
        if not dot:
            if section_name not in {f.name for f in fields(profile)} or section_name in ("name", "description"):
                raise UserError(f"unknown profile setting {key!r}")
            profile = replace(profile, **{section_name: _coerce(text, getattr(profile, section_name))})
            continue
        section = getattr(profile, section_name, None)
        if section is None or not hasattr(section, "__dataclass_fields__"):
            raise UserError(f"unknown profile section {section_name!r}; use record, nets, train, trials or dagger")
        if field_name not in section.__dataclass_fields__:
            raise UserError(
                f"{section_name} has no setting {field_name!r}; it has {', '.join(section.__dataclass_fields__)}"
            )
        try:
            value = _coerce(text, getattr(section, field_name))
        except UserError as err:
            raise UserError(f"--set {key}: {err}") from None
        section = replace(section, **{field_name: value})
        profile = replace(profile, **{section_name: section})
    return profile
