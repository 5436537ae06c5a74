"""The three sensor-fusion networks and a registry by name.

`fusionnav.models.registry` (names, display names, summaries) is torch-free; the nets and the
functions that build them (`build_model`, `make_config`, ...) load torch on first use.
"""

from __future__ import annotations

import importlib

from fusionnav.models.registry import DISPLAY_NAMES, MODEL_NAMES, SUMMARIES, check_model

_LAZY = {
    "MODELS": "nets",
    "FusionNet": "nets",
    "ModelConfig": "nets",
    "NetConEmb": "nets",
    "NetEmb": "nets",
    "NetGated": "nets",
    "build_model": "build",
    "make_config": "build",
    "config_from_json": "build",
    "count_trainable_parameters": "build",
}

__all__ = ["DISPLAY_NAMES", "MODEL_NAMES", "SUMMARIES", "check_model", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(f"fusionnav.models.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'fusionnav.models' has no attribute {name!r}")
