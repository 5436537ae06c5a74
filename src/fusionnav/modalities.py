"""Which inputs a net sees: both (fused) or one, the other zeroed as in the paper's ablation and
sensor-failure trials. Torch-free, so the simulator and the CLI can check a name cheaply."""

from __future__ import annotations

from fusionnav.errors import UserError

MODALITIES = ("fused", "color", "depth")


def check_modality(modality: str) -> str:
    if modality not in MODALITIES:
        raise UserError(f"unknown modality {modality!r}; choose one of {', '.join(MODALITIES)}")
    return modality
