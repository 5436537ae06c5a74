"""Raw sensor frames -> model input tensors. The one place; training and the torch policy use it.

What the inputs are (the color scaling, the two depth encodings, the resizes) is described in
`fusionnav.data.inputs`, which holds the torch-free parts (`InputConfig`, `encode_depth`, the
frame checks) and the NumPy twin of `preprocess` that the ONNX runtime uses; they are re-exported
here. Modality masking zeroes one input after preprocessing, as the paper does for sensor failure.
"""

from __future__ import annotations

import warnings

import numpy as np
import torch
import torch.nn.functional as F

from fusionnav.data.inputs import (  # noqa: F401  (re-exported)
    DEPTH_ENCODINGS,
    DEPTH_RESIZES,
    InputConfig,
    check_depth_encoding,
    check_frames,
    encode_depth,
)
from fusionnav.modalities import MODALITIES, check_modality  # noqa: F401  (re-exported: the data API)

# Frames may be read-only views (memory maps, ROS message buffers); preprocess never writes into
# the tensors that share their memory (it converts to float first), so torch's warning is moot.
warnings.filterwarnings("ignore", "The given NumPy array is not writable")


def preprocess(
    color: np.ndarray, depth: np.ndarray, depth_scale_m: float, config: InputConfig, modality: str = "fused"
) -> tuple[torch.Tensor, torch.Tensor]:
    """Frames (H, W, 3) uint8 + (H, W) uint16, or batches (B, H, W, 3) + (B, H, W), to tensors.

    Returns color (3, h, w) / (B, 3, h, w) and depth (1, h, w) / (B, 1, h, w), float32.
    """
    batched = color.ndim == 4
    if not batched:
        color, depth = color[None], depth[None]
    check_frames(color, depth)
    color_t = torch.from_numpy(np.ascontiguousarray(color)).permute(0, 3, 1, 2).float().div_(255.0)
    depth_t = torch.from_numpy(np.ascontiguousarray(depth).astype(np.float32))[:, None]
    depth_t = depth_t.mul_(depth_scale_m / config.max_depth_m)
    size = tuple(config.input_hw)
    if color_t.shape[-2:] != size:
        color_t = F.interpolate(color_t, size=size, mode="area")
        depth_t = resize_depth(depth_t, size, config.depth_resize)
    depth_t = encode_depth(depth_t, config.depth_encoding, config.floor_cut_over_max)
    color_t, depth_t = apply_modality(color_t, depth_t, modality)
    if not batched:
        return color_t[0], depth_t[0]
    return color_t, depth_t


def resize_depth(depth: torch.Tensor, size: tuple[int, int], resize: str) -> torch.Tensor:
    """Depth (B, 1, H, W), 0 = no reading, to `size`: torch's nearest resize, or with "closest" the
    closest reading over each bin of adaptive pooling (0 where a bin holds none)."""
    if resize != "closest":
        return F.interpolate(depth, size=size, mode="nearest")
    far = torch.where(depth > 0, depth, torch.inf)
    closest = -F.adaptive_max_pool2d(-far, size)
    return torch.where(torch.isinf(closest), 0.0, closest)


def apply_modality(color: torch.Tensor, depth: torch.Tensor, modality: str) -> tuple[torch.Tensor, torch.Tensor]:
    """Zero the input that `modality` leaves out ('color' keeps color, 'depth' keeps depth)."""
    if modality == "color":
        depth = torch.zeros_like(depth)
    elif modality == "depth":
        color = torch.zeros_like(color)
    return color, depth


def color_gains(samples: int, strength: float, generator: torch.Generator | None = None) -> torch.Tensor:
    """Random photometric gains (samples, 3) for `jitter_color`: a brightness factor uniform in
    [1 - strength, 1 + strength] times a factor per channel uniform in [1 - strength/2, 1 + strength/2]
    (a lighting level and a white balance the recordings never had)."""
    brightness = 1 + strength * (2 * torch.rand(samples, 1, generator=generator) - 1)
    channels = 1 + 0.5 * strength * (2 * torch.rand(samples, 3, generator=generator) - 1)
    return brightness * channels


def jitter_color(color: torch.Tensor, gains: torch.Tensor) -> torch.Tensor:
    """Color (3, h, w) or (B, 3, h, w) in [0, 1] scaled channel by channel by `gains` ((3,) or (B, 3)),
    clipped to [0, 1]. A zeroed (dropped) color input stays zero."""
    return (color * gains[..., None, None]).clamp_(0.0, 1.0)


def color_orders(samples: int, probability: float, generator: torch.Generator | None = None) -> torch.Tensor:
    """Channel orders (samples, 3) for `reorder_color`: with `probability` a uniformly random
    permutation of (R, G, B) (identity among them), else the identity."""
    orders = torch.rand(samples, 3, generator=generator).argsort(dim=1)
    shuffled = torch.rand(samples, generator=generator) < probability
    return torch.where(shuffled[:, None], orders, torch.arange(3))


def reorder_color(color: torch.Tensor, orders: torch.Tensor) -> torch.Tensor:
    """Color (3, h, w) or (B, 3, h, w) with its channels taken in `orders` ((3,) or (B, 3))."""
    if color.ndim == 3:
        return color[orders]
    return color[torch.arange(len(color))[:, None], orders]
