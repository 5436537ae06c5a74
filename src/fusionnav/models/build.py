"""Making nets from the registry: a config by name with overrides, a fresh net, parameter counts."""

from __future__ import annotations

from fusionnav import checks
from fusionnav.errors import UserError
from fusionnav.models.nets import MODELS, FusionNet, ModelConfig
from fusionnav.models.registry import check_model


def _spec(name: str):
    return MODELS[check_model(name)]


def make_config(name: str, **overrides) -> ModelConfig:
    """The reference config of net `name`, with any field overridden."""
    config_class = _spec(name).config_class
    known = set(config_class.__dataclass_fields__)
    unknown = set(overrides) - known
    if unknown:
        raise UserError(f"{name} has no setting {', '.join(sorted(unknown))}; it has {', '.join(sorted(known))}")
    overrides = {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()}
    config = config_class(**overrides)
    for field_name, default in config_class.__dataclass_fields__.items():
        value, what = getattr(config, field_name), f"{name} setting {field_name}"
        if field_name == "dropout":
            checks.number(value, what, low=0, high=1, high_open=True)
        elif field_name == "turn_classes_radps":
            checks.turn_classes(value, what)
        elif isinstance(default.default, tuple) or field_name == "input_hw":
            checks.sizes(value, what, length=2 if field_name == "input_hw" else None)
        else:
            checks.count(value, what)
    return config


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
