"""Raw sensor frames -> model input tensors. The one place; training and every policy use it.

Color: (H, W, 3) uint8 RGB -> (3, h, w) float in [0, 1], area-resized.
Depth: (H, W) uint16 in sensor units -> (1, h, w) float in [0, 1], nearest-resized so that invalid
pixels (0) stay 0 rather than smearing into their neighbours. Two encodings (`depth_encoding`):

- "depth" (the default, and the encoding of runs made before `depth_encoding` existed):
  metres / max_depth_m, 0 for none, so that no reading looks like a wall at the lens.
- "nearness": 1 - metres / max_depth_m for a reading, 0 for none. Near things are large, and
  "no reading" (beyond the sensor's range, or a hole beside an edge) reads like "far away", which
  is what it almost always means. (In the quick lever study it drove within noise of "depth".)
Modality masking zeroes one input after preprocessing, as the paper does for sensor failure.
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F

from fusionnav.errors import UserError
from fusionnav.modalities import MODALITIES, check_modality  # noqa: F401  (re-exported: the data API)

# Frames may be read-only views (memory maps, ROS message buffers); preprocess never writes into
# the tensors that share their memory (it converts to float first), so torch's warning is moot.
warnings.filterwarnings("ignore", "The given NumPy array is not writable")

DEPTH_ENCODINGS = ("nearness", "depth")


@dataclass
class InputConfig:
    """How frames become model inputs; saved in every run directory."""

    input_hw: tuple[int, int] = (90, 160)
    max_depth_m: float = 6.0  # depth beyond this is clipped
    depth_encoding: str = "depth"  # see the module docstring

    def __post_init__(self):
        check_depth_encoding(self.depth_encoding)

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, raw: dict) -> InputConfig:
        return cls(input_hw=tuple(raw["input_hw"]), max_depth_m=float(raw["max_depth_m"]),
                   depth_encoding=raw.get("depth_encoding", "depth"))  # runs from before the field


def check_depth_encoding(encoding: str) -> str:
    if encoding not in DEPTH_ENCODINGS:
        raise UserError(f"unknown depth encoding {encoding!r}; choose from {', '.join(DEPTH_ENCODINGS)}")
    return encoding


def encode_depth(depth_over_max: torch.Tensor, encoding: str) -> torch.Tensor:
    """Depth in units of max_depth_m (0 = no reading) -> the net's depth input."""
    depth_over_max = depth_over_max.clamp(0.0, 1.0)
    if encoding == "nearness":
        return torch.where(depth_over_max > 0, 1.0 - depth_over_max, torch.zeros_like(depth_over_max))
    return depth_over_max


def preprocess(color: np.ndarray, depth: np.ndarray, depth_scale_m: float, config: InputConfig,
               modality: str = "fused") -> tuple[torch.Tensor, torch.Tensor]:
    """Frames (H, W, 3) uint8 + (H, W) uint16, or batches (B, H, W, 3) + (B, H, W), to tensors.

    Returns color (3, h, w) / (B, 3, h, w) and depth (1, h, w) / (B, 1, h, w), float32.
    """
    batched = color.ndim == 4
    if not batched:
        color, depth = color[None], depth[None]
    if color.ndim != 4 or color.shape[-1] != 3:
        raise UserError(f"color must be (H, W, 3) RGB, got shape {tuple(color.shape[1:])}")
    if depth.ndim != 3:
        raise UserError(f"depth must be (H, W), got shape {tuple(depth.shape[1:])}")
    if color.shape[1:3] != depth.shape[1:3]:
        raise UserError(f"depth image is {depth.shape[1]}x{depth.shape[2]} but color is "
                        f"{color.shape[1]}x{color.shape[2]}; depth must be aligned to color")
    color_t = torch.from_numpy(np.ascontiguousarray(color)).permute(0, 3, 1, 2).float().div_(255.0)
    depth_t = torch.from_numpy(np.ascontiguousarray(depth).astype(np.float32))[:, None]
    depth_t = encode_depth(depth_t.mul_(depth_scale_m / config.max_depth_m), config.depth_encoding)
    size = tuple(config.input_hw)
    if color_t.shape[-2:] != size:
        color_t = F.interpolate(color_t, size=size, mode="area")
        depth_t = F.interpolate(depth_t, size=size, mode="nearest")
    color_t, depth_t = apply_modality(color_t, depth_t, modality)
    if not batched:
        return color_t[0], depth_t[0]
    return color_t, depth_t


def apply_modality(color: torch.Tensor, depth: torch.Tensor, modality: str) -> tuple[torch.Tensor, torch.Tensor]:
    """Zero the input that `modality` leaves out ('color' keeps color, 'depth' keeps depth)."""
    if modality == "color":
        depth = torch.zeros_like(depth)
    elif modality == "depth":
        color = torch.zeros_like(color)
    return color, depth
