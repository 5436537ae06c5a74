"""The three sensor-fusion networks and a registry by name."""

from __future__ import annotations

from fusionnav.errors import UserError
from fusionnav.models.nets import MODELS, FusionNet, ModelConfig, NetConEmb, NetEmb, NetGated

__all__ = ["MODELS", "FusionNet", "ModelConfig", "NetConEmb", "NetEmb", "NetGated",
           "build_model", "make_config", "config_from_json", "count_trainable_parameters"]


def _spec(name: str):
    if name not in MODELS:
        raise UserError(f"unknown model {name!r}; choose one of {', '.join(MODELS)}")
    return MODELS[name]


def make_config(name: str, **overrides) -> ModelConfig:
    """The reference config of net `name`, with any field overridden."""
    config_class = _spec(name).config_class
    known = set(config_class.__dataclass_fields__)
    unknown = set(overrides) - known
    if unknown:
        raise UserError(f"{name} has no setting {', '.join(sorted(unknown))}; it has {', '.join(sorted(known))}")
    overrides = {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()}
    return config_class(**overrides)


def config_from_json(raw: dict) -> ModelConfig:
    raw = dict(raw)
    return make_config(raw.pop("name"), **raw)


def build_model(config: ModelConfig | str) -> FusionNet:
    """A fresh net from a config or a registry name (reference sizes)."""
    if isinstance(config, str):
        config = make_config(config)
    try:
        return _spec(config.name).model_class(config)
    except ValueError as err:
        raise UserError(str(err)) from None


def count_trainable_parameters(model) -> int:
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
