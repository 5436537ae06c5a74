"""How raw frames become model inputs, torch-free: the settings a run saves (`InputConfig`), the
depth encoding, the frame checks, and the NumPy preprocessing the ONNX runtime uses.

Color: (H, W, 3) uint8 RGB -> (3, h, w) float in [0, 1], area-resized.
Depth: (H, W) uint16 in sensor units -> (1, h, w) float in [0, 1], resized so that invalid pixels
(0) stay 0 rather than smearing into their neighbours. Two resizes (`depth_resize`):

- "nearest" (the default, and the resize of runs made before `depth_resize` existed): torch's
  nearest-neighbour resize, one pixel of each block.
- "closest": the closest reading in each block (0 only where the whole block has none), so that a
  thin chair leg or stool leg narrower than a block is not dropped, and a hole never hides a reading.

Four encodings (`depth_encoding`):

- "depth" (the default, and the encoding of runs made before `depth_encoding` existed):
  metres / max_depth_m, 0 for none, so that no reading looks like a wall at the lens.
- "nearness": 1 - metres / max_depth_m for a reading, 0 for none. Near things are large, and
  "no reading" (beyond the sensor's range, or a hole beside an edge) reads like "far away", which
  is what it almost always means. (In the quick lever study it drove within noise of "depth".)
- "inverse": k / (metres / max_depth_m + k) for a reading, 0 for none, with k = INVERSE_DEPTH_HALF
  (0.08: 0.48 m at the default 6 m reads 0.5). Like a stereo camera's disparity it spends its range
  near the lens (0.3 m reads 0.62, 1 m 0.32, 3 m 0.14, 6 m 0.07), where a robot passing a wall or
  a walker has centimetres to spare; "no reading" reads as far away, as with "nearness". (In the
  quick lever study it drove within noise of "nearness".)
- "floor": "nearness" with the floor taken out. A reading in input row i at or beyond
  `floor_cut_m[i]` (metres) lies within FLOOR_CLEARANCE_M of a flat floor, seen from the camera's
  mount, and reads 0, like no reading; what stands above the floor (walls, obstacles, people) reads
  as with "nearness". `floor_cut_rows_m` gives the cuts for a camera's mount and intrinsics, so the
  robot that drives the net must carry its camera where the recording's was.

Training and the torch policy preprocess with torch (`fusionnav.data.transforms.preprocess`);
`preprocess_numpy` does the same for one frame in NumPy, and a test holds the two equal.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from fusionnav import checks
from fusionnav.errors import UserError

DEPTH_ENCODINGS = ("nearness", "depth", "inverse", "floor")
FLOOR_CLEARANCE_M = 0.03  # "floor": a reading this near the floor plane, or below it, counts as floor
INVERSE_DEPTH_HALF = 0.08  # "inverse": the depth, as a share of max_depth_m, that reads 0.5
DEPTH_RESIZES = ("nearest", "closest")


@dataclass
class InputConfig:
    """How frames become model inputs; saved in every run directory."""

    input_hw: tuple[int, int] = (90, 160)
    max_depth_m: float = 6.0  # depth beyond this is clipped
    depth_encoding: str = "depth"  # see the module docstring
    depth_resize: str = "nearest"  # see the module docstring
    floor_cut_m: tuple[float, ...] = ()  # "floor" only: per input row, where the floor begins (m)

    def __post_init__(self):
        self.input_hw = checks.sizes(self.input_hw, "input_hw", length=2)
        checks.number(self.max_depth_m, "max_depth_m", low=0, low_open=True)
        check_depth_encoding(self.depth_encoding)
        check_depth_resize(self.depth_resize)
        self.floor_cut_m = tuple(float(c) for c in self.floor_cut_m)
        if self.depth_encoding == "floor":
            if len(self.floor_cut_m) != self.input_hw[0] or not all(0 < c < 1e6 for c in self.floor_cut_m):
                raise UserError(
                    f"depth encoding 'floor' needs one positive floor cut per input row ({self.input_hw[0]}), "
                    f"got {len(self.floor_cut_m)}"
                )
        elif self.floor_cut_m:
            raise UserError(f"floor_cut_m is for depth encoding 'floor', not {self.depth_encoding!r}")

    @property
    def floor_cut_over_max(self) -> np.ndarray | None:
        """The floor cuts in units of max_depth_m, (h, 1) float32, for `encode_depth`; None without them."""
        if not self.floor_cut_m:
            return None
        return (np.asarray(self.floor_cut_m, dtype=np.float32) / np.float32(self.max_depth_m)).reshape(-1, 1)

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, raw: dict) -> InputConfig:
        return cls(
            input_hw=tuple(raw["input_hw"]),
            max_depth_m=float(raw["max_depth_m"]),
            depth_encoding=raw.get("depth_encoding", "depth"),
            depth_resize=raw.get("depth_resize", "nearest"),
            floor_cut_m=tuple(raw.get("floor_cut_m", ())),
        )  # runs from before the fields


def check_depth_encoding(encoding: str) -> str:
    if encoding not in DEPTH_ENCODINGS:
        raise UserError(f"unknown depth encoding {encoding!r}; choose from {', '.join(DEPTH_ENCODINGS)}")
    return encoding


def check_depth_resize(resize: str) -> str:
    if resize not in DEPTH_RESIZES:
        raise UserError(f"unknown depth resize {resize!r}; choose from {', '.join(DEPTH_RESIZES)}")
    return resize


def encode_depth(depth_over_max, encoding: str, floor_cut_over_max: np.ndarray | None = None):
    """Depth in units of max_depth_m (0 = no reading), (..., h, w) -> the net's depth input. Takes a
    NumPy array or a torch tensor (also inside an exported graph) and returns the same kind;
    "floor" takes `InputConfig.floor_cut_over_max`."""
    depth_over_max = depth_over_max.clip(0.0, 1.0)
    if encoding == "nearness":
        return (depth_over_max > 0) * (1.0 - depth_over_max)
    if encoding == "floor":
        if floor_cut_over_max is None:
            raise ValueError("depth encoding 'floor' needs floor_cut_over_max")
        cut = (
            floor_cut_over_max
            if isinstance(depth_over_max, np.ndarray)
            else depth_over_max.new_tensor(floor_cut_over_max)
        )
        return (depth_over_max > 0) * (depth_over_max < cut) * (1.0 - depth_over_max)
    if encoding == "inverse":
        return (depth_over_max > 0) * (INVERSE_DEPTH_HALF / (depth_over_max + INVERSE_DEPTH_HALF))
    return depth_over_max


def check_frames(color: np.ndarray, depth: np.ndarray) -> None:
    """Batches (B, H, W, 3) color and (B, H, W) depth that preprocessing can take, or a UserError."""
    if color.ndim != 4 or color.shape[-1] != 3:
        raise UserError(f"color must be (H, W, 3) RGB, got shape {tuple(color.shape[1:])}")
    if depth.ndim != 3:
        raise UserError(f"depth must be (H, W), got shape {tuple(depth.shape[1:])}")
    if color.shape[1:3] != depth.shape[1:3]:
        raise UserError(
            f"depth image is {depth.shape[1]}x{depth.shape[2]} but color is "
            f"{color.shape[1]}x{color.shape[2]}; depth must be aligned to color"
        )


def preprocess_numpy(
    color: np.ndarray, depth: np.ndarray, depth_scale_m: float, config: InputConfig
) -> tuple[np.ndarray, np.ndarray]:
    """One frame (H, W, 3) uint8 + (H, W) uint16 -> color (3, h, w) and depth (1, h, w) float32, as
    `transforms.preprocess` makes them: torch's area resize (adaptive average pooling) and nearest
    resize (or the closest reading over adaptive pooling's bins), index for index."""
    check_frames(color[None], depth[None])
    (h, w), (frame_h, frame_w) = config.input_hw, depth.shape
    color_f = color.astype(np.float32) / 255.0
    if (frame_h, frame_w) != (h, w):
        color_f = _area_resize(_area_resize(color_f, h, axis=0), w, axis=1)
        if config.depth_resize == "closest":
            depth = _closest_resize(_closest_resize(depth, h, axis=0), w, axis=1)
        else:
            depth = depth[_nearest_index(frame_h, h)][:, _nearest_index(frame_w, w)]
    depth_f = encode_depth(
        depth.astype(np.float32) * np.float32(depth_scale_m / config.max_depth_m),
        config.depth_encoding,
        config.floor_cut_over_max,
    )
    return np.ascontiguousarray(color_f.transpose(2, 0, 1)), depth_f[None]


def floor_cut_rows_m(
    input_h: int,
    frame_h: int,
    fy: float,
    cy: float,
    height_m: float,
    pitch_down_deg: float,
    max_depth_m: float,
    depth_resize: str = "nearest",
    clearance_m: float = FLOOR_CLEARANCE_M,
) -> tuple[float, ...]:
    """The "floor" encoding's cuts: for each of `input_h` input rows, the depth (m) at which a flat floor
    seen through the frame row that the resize reads (nearest: its pixel; closest: its bin's lowest row,
    where the floor is nearest) comes within `clearance_m` of the floor plane. A camera at `height_m`
    above the floor tilted `pitch_down_deg` down, pinhole intrinsics `fy`, `cy` (pixels, frame rows);
    rows that see no floor (at or above the horizon) cut at `max_depth_m`, beyond every reading."""
    check_depth_resize(depth_resize)
    if not 0 < clearance_m < height_m:
        raise UserError(f"floor clearance {clearance_m} m must lie between 0 and the camera height {height_m} m")
    out = np.arange(input_h)
    if depth_resize == "closest":
        rows = -(-(out + 1) * frame_h // input_h) - 1
    else:
        rows = _nearest_index(frame_h, input_h)
    pitch = np.radians(pitch_down_deg)
    # how far below the lens each row's ray falls per metre of depth (<= 0: it never meets the floor)
    drop_per_m = np.sin(pitch) + (rows - cy) / fy * np.cos(pitch)
    cut = np.where(drop_per_m > 0, (height_m - clearance_m) / np.maximum(drop_per_m, 1e-12), max_depth_m)
    return tuple(float(c) for c in np.minimum(cut, max_depth_m))


def _area_resize(image: np.ndarray, size: int, axis: int) -> np.ndarray:
    """Means over the bins of torch's adaptive average pooling along `axis`: output i averages
    input [floor(i n / size), ceil((i + 1) n / size))."""
    n = image.shape[axis]
    out = np.arange(size)
    start, end = out * n // size, -(-(out + 1) * n // size)
    sums = np.cumsum(image, axis=axis, dtype=np.float64)
    sums = np.concatenate([np.zeros_like(np.take(sums, [0], axis=axis)), sums], axis=axis)
    counts = np.expand_dims(end - start, tuple(a for a in range(image.ndim) if a != axis))
    return ((np.take(sums, end, axis=axis) - np.take(sums, start, axis=axis)) / counts).astype(np.float32)


def _nearest_index(n: int, size: int) -> np.ndarray:
    """The input index torch's nearest resize takes for each of `size` outputs: floor(i * n / size) in float32."""
    scale = np.float32(n) / np.float32(size)
    return np.minimum(np.floor(np.arange(size, dtype=np.float32) * scale).astype(np.int64), n - 1)


def closest_reading(depth: np.ndarray, axis) -> np.ndarray:
    """The smallest nonzero value of uint16 `depth` along `axis` (an int or a tuple), 0 where all are 0:
    no reading (0) wraps round to the largest value on subtracting 1, and back on adding it."""
    return (depth.astype(np.uint16) - np.uint16(1)).min(axis=axis) + np.uint16(1)


def _closest_resize(depth: np.ndarray, size: int, axis: int) -> np.ndarray:
    """`closest_reading` over each bin of torch's adaptive pooling along `axis` (as `_area_resize`)."""
    n = depth.shape[axis]
    out = np.arange(size)
    start, end = out * n // size, -(-(out + 1) * n // size)
    return np.stack(
        [closest_reading(np.take(depth, range(a, b), axis=axis), axis) for a, b in zip(start, end)], axis=axis
    )
