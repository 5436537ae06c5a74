"""The simulated RealSense D415: where it sits on the robot, and what its sensor does to images.

`CameraParams` is the geometry (resolution, field of view, mounting). `SensorParams` holds the
sensor's traits, each with a strength that 0 (or None) switches off; `SensorParams.ideal()`
switches them all off. `SensorModel` turns a perfect render (colour, metric z-depth) into what
the D415 would deliver: colour (H, W, 3) uint8 RGB and depth (H, W) uint16 millimetres, 0 where
the sensor has no reading.

Depth traits: readings nearer than `min_range_m` or beyond `max_range_m` are 0; Gaussian noise
with standard deviation `depth_noise_per_m2 * z²` (stereo error grows with distance squared;
0.0025 m⁻¹ gives 1 cm at 2 m); holes beside depth edges (the background pixel just left of a
nearer surface, which the D415's left-referenced stereo pair sees in one view only), each kept
with `edge_hole_probability`; 1 mm quantization. Colour traits: an exposure gain drawn once per episode within `exposure_range`
and varied by `exposure_jitter` per frame, plus per-pixel noise of `color_noise_std` levels.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from fusionnav.data.episodes import CameraIntrinsics
from fusionnav.data.inputs import floor_cut_rows_m
from fusionnav.errors import UserError

DEPTH_SCALE_M = 0.001  # depth units are millimetres, as the D415 reports
PITCH_DOWN_RANGE_DEG = (-45.0, 60.0)  # the camera tilts the simulator accepts (below the horizon)
HEIGHT_RANGE_M = (0.05, 2.0)  # and the lens heights above the floor


@dataclass(frozen=True)
class CameraParams:
    """Image size and the camera's pose on the robot (metres, degrees)."""

    width: int = 424
    height: int = 240
    vertical_fov_deg: float = 42.0  # D415 colour: about 69° x 42° at 16:9
    height_m: float = 0.4  # lens above the floor
    forward_m: float = 0.1  # lens ahead of the robot's centre
    pitch_down_deg: float = 10.0  # tilted down so obstacles close ahead stay in view

    def __post_init__(self):
        if not (
            isinstance(self.width, int)
            and isinstance(self.height, int)
            and 16 <= self.width <= 4096
            and 16 <= self.height <= 4096
        ):
            raise UserError(f"camera resolution {self.width}x{self.height} is not usable; use e.g. 424x240 or 160x90")
        if not 10 <= self.vertical_fov_deg <= 120:
            raise UserError(f"vertical field of view {self.vertical_fov_deg}° is outside 10–120°")
        if not HEIGHT_RANGE_M[0] <= self.height_m <= HEIGHT_RANGE_M[1]:
            raise UserError(f"camera height {self.height_m} m is outside {HEIGHT_RANGE_M[0]:g}–{HEIGHT_RANGE_M[1]:g} m")
        low, high = PITCH_DOWN_RANGE_DEG
        if not low <= self.pitch_down_deg <= high:
            raise UserError(f"camera pitch {self.pitch_down_deg}° is outside {low:g}–{high:g}°")

    def floor_seen_from_m(self) -> float:
        """How far ahead of the lens the image's lower edge meets a flat floor: inf if that edge looks above
        the horizon, 0 if it looks straight down or behind."""
        lowest_ray_deg = self.pitch_down_deg + self.vertical_fov_deg / 2
        if lowest_ray_deg <= 0:
            return math.inf
        return self.height_m / math.tan(math.radians(lowest_ray_deg)) if lowest_ray_deg < 90 else 0.0

    def floor_cut_rows_m(self, input_h: int, max_depth_m: float, depth_resize: str = "nearest") -> tuple[float, ...]:
        """The "floor" depth encoding's cut per input row for this camera's frames and mount (data.inputs)."""
        intrinsics = self.intrinsics()
        return floor_cut_rows_m(
            input_h,
            self.height,
            intrinsics.fy,
            intrinsics.cy,
            self.height_m,
            self.pitch_down_deg,
            max_depth_m,
            depth_resize,
        )

    @property
    def horizontal_fov_deg(self) -> float:
        return math.degrees(2 * math.atan(self.width / self.height * math.tan(math.radians(self.vertical_fov_deg) / 2)))

    def intrinsics(self) -> CameraIntrinsics:
        return CameraIntrinsics.from_fov(self.width, self.height, self.vertical_fov_deg)

    def to_json(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class SensorParams:
    """D415-like sensor traits; see the module docstring. Set a strength to 0 to switch it off."""

    min_range_m: float = 0.3
    max_range_m: float | None = 6.0  # None: no far limit
    depth_noise_per_m2: float = 0.0025
    edge_hole_jump: float = 0.06  # a neighbour further by more than this fraction of the depth makes an edge
    edge_hole_probability: float = 0.6
    exposure_range: tuple[float, float] = (0.75, 1.25)
    exposure_jitter: float = 0.03
    color_noise_std: float = 3.0  # uint8 levels

    def __post_init__(self):
        if self.min_range_m < 0 or (self.max_range_m is not None and self.max_range_m <= self.min_range_m):
            raise UserError(f"depth range {self.min_range_m}–{self.max_range_m} m is empty")
        if self.depth_noise_per_m2 < 0 or self.color_noise_std < 0 or self.exposure_jitter < 0:
            raise UserError("sensor noise strengths must be >= 0")
        if not 0 <= self.edge_hole_probability <= 1:
            raise UserError(f"edge_hole_probability must be within 0–1, got {self.edge_hole_probability}")
        low, high = self.exposure_range
        if not 0 < low <= high:
            raise UserError(f"exposure_range must be 0 < low <= high, got {low},{high}")

    @classmethod
    def ideal(cls) -> SensorParams:
        """A perfect sensor: no range limits beyond the far plane, no noise, no holes, fixed exposure."""
        return cls(
            min_range_m=0.0,
            max_range_m=None,
            depth_noise_per_m2=0.0,
            edge_hole_probability=0.0,
            exposure_range=(1.0, 1.0),
            exposure_jitter=0.0,
            color_noise_std=0.0,
        )

    def to_json(self) -> dict:
        raw = asdict(self)
        raw["exposure_range"] = list(self.exposure_range)
        return raw


_BANK_PAD = 16  # noise fields are drawn once, a little larger, and cut at random offsets per frame


class SensorModel:
    """Applies `SensorParams` to perfect renders; one per episode (it holds the episode's exposure)."""

    def __init__(self, params: SensorParams, width: int, height: int, rng: np.random.Generator):
        self.params = params
        self.rng = rng
        self.exposure = float(rng.uniform(*params.exposure_range))
        shape = (height + _BANK_PAD, width + _BANK_PAD)
        self._depth_bank = rng.standard_normal((2, *shape), dtype=np.float32) if params.depth_noise_per_m2 > 0 else None
        self._color_bank = (
            rng.normal(0, params.color_noise_std, (2, *shape, 3)).astype(np.float32)
            if params.color_noise_std > 0
            else None
        )
        self._hole_bank = rng.random((2, *shape), dtype=np.float32) if 0 < params.edge_hole_probability < 1 else None
        self._hw = (height, width)

    def _noise(self, bank: np.ndarray) -> np.ndarray:
        k, dy, dx = self.rng.integers(len(bank)), self.rng.integers(_BANK_PAD), self.rng.integers(_BANK_PAD)
        return bank[k, dy : dy + self._hw[0], dx : dx + self._hw[1]]

    def color(self, rgb: np.ndarray) -> np.ndarray:
        p = self.params
        gain = (
            self.exposure * (1 + p.exposure_jitter * float(self.rng.standard_normal()))
            if p.exposure_jitter
            else self.exposure
        )
        if gain == 1.0 and self._color_bank is None:
            return rgb
        out = rgb.astype(np.float32)
        out *= gain
        if self._color_bank is not None:
            out += self._noise(self._color_bank)
        np.clip(out, 0, 255, out=out)
        return out.astype(np.uint8)

    def depth(self, depth_m: np.ndarray) -> np.ndarray:
        """Metric z-depth (H, W) float -> uint16 millimetres with the sensor's traits; 0 = no reading."""
        p = self.params
        z = depth_m.astype(np.float32, copy=True)
        valid = z >= p.min_range_m
        if p.max_range_m is not None:
            valid &= z <= p.max_range_m
        if p.edge_hole_probability > 0:
            valid &= ~self._edge_holes(z)
        if self._depth_bank is not None:
            z += p.depth_noise_per_m2 * z * z * self._noise(self._depth_bank)
        z *= 1.0 / DEPTH_SCALE_M
        z += 0.5
        np.clip(z, 0, 65535, out=z)
        out = z.astype(np.uint16)
        out[~valid] = 0
        return out

    def _edge_holes(self, z: np.ndarray) -> np.ndarray:
        """Background pixels whose right neighbour is nearer by the jump, each kept with edge_hole_probability."""
        holes = np.zeros(z.shape, dtype=bool)
        holes[:, :-1] = z[:, :-1] > z[:, 1:] * (1 + self.params.edge_hole_jump)
        if self._hole_bank is not None:
            holes &= self._noise(self._hole_bank) < self.params.edge_hole_probability
        return holes
