"""The policy interface: raw frames in, angular velocity out.

Frames come as the sensor delivers them: color (H, W, 3) uint8 RGB, depth (H, W) uint16 in units
of `depth_scale_m` metres. The policy owns preprocessing, so what runs on the robot is what was
evaluated offline.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from fusionnav.data.inputs import InputConfig


@runtime_checkable
class Policy(Protocol):
    """What every backend offers (`TorchPolicy`, `OnnxPolicy`)."""

    name: str  # the net's registry name, e.g. "netemb"
    modality: str  # the inputs it sees: "fused", "color" or "depth" (the other zeroed)
    input_config: InputConfig  # how it turns frames into model inputs

    def __call__(self, color: np.ndarray, depth: np.ndarray, depth_scale_m: float = 0.001) -> float:
        """One pair of raw frames -> angular velocity, rad/s."""
