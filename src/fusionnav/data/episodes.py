"""Episodes on disk: one format for every source (simulator, ROS recorder, bag import).

A dataset directory looks like::

    DATA/
      dataset.json                  # {"format": "fusionnav-episodes", "version": 1}
      episodes/
        <episode name>/
          meta.json                 # source, environment, intrinsics, depth scale, frame shapes
          color.u8                  # raw frames appended back to back, (H, W, 3) uint8 RGB
          depth.u16                 # raw frames appended back to back, (H, W) uint16, little endian
          frames.csv                # one committed row per frame: timestamp, angular, linear velocity
          view_rays.f32             # optional (simulator): per frame, the free distance along each
                                    # ray in view, float32 metres (meta.json's view_rays says which rays)

Why raw append-only files: a frame is written as two appends plus one CSV row, flushed at once,
so a recording killed at any moment keeps every frame whose row reached the disk (the row is
written last, so a row always points at complete images).  Reading is a memory map: random
access costs one page fault, nothing is decoded, and a data set larger than RAM is paged in by
the OS only where the loader touches it.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from fusionnav.atomic import write_json_atomic
from fusionnav.errors import UserError

FORMAT_NAME = "fusionnav-episodes"
FORMAT_VERSION = 1
FRAMES_HEADER = ["timestamp_s", "angular_velocity_radps", "linear_velocity_mps"]
_EPISODE_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


class DatasetError(UserError):
    """A dataset or episode on disk is missing, inconsistent or corrupt (message names which)."""


@dataclass
class CameraIntrinsics:
    """Pinhole intrinsics of the color image (depth is aligned to it), pixels."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_fov(cls, width: int, height: int, vertical_fov_deg: float) -> CameraIntrinsics:
        fy = 0.5 * height / math.tan(math.radians(vertical_fov_deg) / 2)
        return cls(width, height, fy, fy, (width - 1) / 2, (height - 1) / 2)


@dataclass
class EpisodeMeta:
    """What one episode is and how to read its frames."""

    source: str  # "sim", "ros", "bag", ...
    environment: str  # e.g. "known-00012" or "lab corridor 2"
    family: str  # "known", "unknown", or free text for real data
    color_shape: tuple[int, int, int]  # (H, W, 3)
    depth_shape: tuple[int, int]  # (H, W)
    depth_scale_m: float = 0.001  # metres per depth unit (the D415 reports millimetres)
    intrinsics: CameraIntrinsics | None = None
    extra: dict = field(default_factory=dict)  # source-specific: world seed, bag path, ...
    # simulator only: {"count": R, "half_angle_deg": a, "range_m": r}, R rays evenly across ±a deg of
    # the heading (right to left), each holding how far the robot could drive along it (<= r m)
    view_rays: dict | None = None

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, raw: dict) -> EpisodeMeta:
        intr = raw.get("intrinsics")
        return cls(
            source=raw["source"],
            environment=raw["environment"],
            family=raw["family"],
            color_shape=tuple(raw["color_shape"]),
            depth_shape=tuple(raw["depth_shape"]),
            depth_scale_m=float(raw.get("depth_scale_m", 0.001)),
            intrinsics=CameraIntrinsics(**intr) if intr else None,
            extra=dict(raw.get("extra", {})),
            view_rays=_view_rays(raw.get("view_rays")),
        )


def _view_rays(raw) -> dict | None:
    if raw is None:
        return None
    count, half_angle_deg, range_m = int(raw["count"]), float(raw["half_angle_deg"]), float(raw["range_m"])
    if count < 1 or not (0 < half_angle_deg < 90) or not (math.isfinite(range_m) and range_m > 0):
        raise ValueError(f"view_rays {raw} needs count >= 1, 0 < half_angle_deg < 90, range_m > 0")
    return {"count": count, "half_angle_deg": half_angle_deg, "range_m": range_m}


def init_dataset(root: str | Path) -> Path:
    """Create (or accept) a dataset directory and return its path."""
    root = Path(root)
    marker = root / "dataset.json"
    if marker.exists():
        _check_marker(root)
    else:
        if root.exists() and any(p.name != "episodes" for p in root.iterdir()):
            raise DatasetError(f"{root} exists and is not a fusionnav dataset; choose an empty or new directory")
        (root / "episodes").mkdir(parents=True, exist_ok=True)
        write_json_atomic(marker, {"format": FORMAT_NAME, "version": FORMAT_VERSION})
    (root / "episodes").mkdir(exist_ok=True)
    return root


def _check_marker(root: Path) -> None:
    try:
        marker = json.loads((root / "dataset.json").read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise DatasetError(f"{root}/dataset.json is unreadable ({err}); is this a fusionnav dataset?") from None
    if marker.get("format") != FORMAT_NAME:
        raise DatasetError(f"{root} is not a fusionnav dataset (dataset.json format is {marker.get('format')!r})")
    if marker.get("version", 0) > FORMAT_VERSION:
        raise DatasetError(f"{root} uses dataset format version {marker['version']}; upgrade fusionnav to read it")


class EpisodeWriter:
    """Append frames to a new episode; every `append` is on disk when it returns.

    Use as a context manager, or call `close()`. An episode left without `close()` (a killed
    process) is still readable: it holds every frame appended before the kill.
    """

    def __init__(self, dataset_root: str | Path, name: str, meta: EpisodeMeta, fsync_every: int = 0):
        if not _EPISODE_NAME.match(name):
            raise DatasetError(f"episode name {name!r} may hold only letters, digits, '_', '-' and '.'")
        root = init_dataset(dataset_root)
        self.path = root / "episodes" / name
        if self.path.exists():
            raise DatasetError(f"episode {self.path} already exists; pick a new name or a new --out directory")
        self.path.mkdir(parents=True)
        self.meta = meta
        self._color_shape = tuple(meta.color_shape)
        self._depth_shape = tuple(meta.depth_shape)
        write_json_atomic(self.path / "meta.json", meta.to_json())
        self._color = open(self.path / "color.u8", "ab", buffering=0)
        self._depth = open(self.path / "depth.u16", "ab", buffering=0)
        self._ray_count = meta.view_rays["count"] if meta.view_rays else 0
        self._rays = open(self.path / "view_rays.f32", "ab", buffering=0) if self._ray_count else None
        self._frames = open(self.path / "frames.csv", "a", newline="")
        self._frames.write(",".join(FRAMES_HEADER) + "\n")
        self._frames.flush()
        self._fsync_every = fsync_every
        self.num_frames = 0

    def append(
        self,
        color: np.ndarray,
        depth: np.ndarray,
        angular_velocity_radps: float,
        linear_velocity_mps: float,
        timestamp_s: float,
        view_rays_m: np.ndarray | None = None,
    ) -> None:
        """Write one synchronized frame and its command label (and, when the episode has them, its view rays)."""
        if color.shape != self._color_shape or color.dtype != np.uint8:
            raise DatasetError(
                f"color frame is {color.shape} {color.dtype}; this episode takes {self._color_shape} uint8"
            )
        if depth.shape != self._depth_shape or depth.dtype != np.uint16:
            raise DatasetError(
                f"depth frame is {depth.shape} {depth.dtype}; this episode takes {self._depth_shape} uint16"
            )
        values = (float(timestamp_s), float(angular_velocity_radps), float(linear_velocity_mps))
        if not all(math.isfinite(v) for v in values):
            raise DatasetError(f"frame {self.num_frames} has a non-finite label {values}")
        if self._rays is not None:
            rays = np.asarray(view_rays_m, dtype="<f4") if view_rays_m is not None else None
            if rays is None or rays.shape != (self._ray_count,) or not np.isfinite(rays).all():
                raise DatasetError(f"frame {self.num_frames} needs {self._ray_count} finite view-ray distances")
        elif view_rays_m is not None:
            raise DatasetError("this episode's meta.json declares no view_rays; its frames take none")
        self._color.write(np.ascontiguousarray(color).tobytes())
        self._depth.write(np.ascontiguousarray(depth, dtype="<u2").tobytes())
        if self._rays is not None:
            self._rays.write(rays.tobytes())
        self._frames.write(f"{values[0]:.6f},{values[1]:.9g},{values[2]:.9g}\n")
        self._frames.flush()
        self.num_frames += 1
        if self._fsync_every and self.num_frames % self._fsync_every == 0:
            for handle in self._handles():
                os.fsync(handle.fileno())

    def _handles(self) -> list:
        return [h for h in (self._color, self._depth, self._rays, self._frames) if h is not None]

    def close(self) -> None:
        for handle in self._handles():
            if not handle.closed:
                handle.flush()
                os.fsync(handle.fileno())
                handle.close()

    def __enter__(self) -> EpisodeWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Episode:
    """A checked, memory-mapped episode. `color[i]` is (H, W, 3) uint8, `depth[i]` (H, W) uint16;
    `view_rays_m[i]` (R,) float32 metres where the episode has view rays, else `view_rays_m` is None."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.name = self.path.name
        meta_path = self.path / "meta.json"
        if not meta_path.is_file():
            raise DatasetError(f"episode {self.path}: meta.json is missing")
        try:
            self.meta = EpisodeMeta.from_json(json.loads(meta_path.read_text()))
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
            raise DatasetError(f"episode {self.path}: meta.json is invalid ({err})") from None
        labels = self._read_labels()
        self.timestamps_s = labels[:, 0]
        self.angular_velocity_radps = labels[:, 1]
        self.linear_velocity_mps = labels[:, 2]
        n = len(labels)
        self.color = self._map("color.u8", np.uint8, tuple(self.meta.color_shape), n)
        self.depth = self._map("depth.u16", np.dtype("<u2"), tuple(self.meta.depth_shape), n)
        rays = self.meta.view_rays
        self.view_rays_m = self._map("view_rays.f32", np.dtype("<f4"), (rays["count"],), n) if rays else None

    def __len__(self) -> int:
        return len(self.angular_velocity_radps)

    @property
    def duration_s(self) -> float:
        return float(self.timestamps_s[-1] - self.timestamps_s[0]) if len(self) > 1 else 0.0

    def _read_labels(self) -> np.ndarray:
        frames_path = self.path / "frames.csv"
        if not frames_path.is_file():
            raise DatasetError(f"episode {self.path}: frames.csv is missing")
        text = frames_path.read_text()
        if text and not text.endswith("\n"):  # a kill mid-row: the last row was never committed
            text = text[: text.rfind("\n") + 1]
        rows = list(csv.reader(text.splitlines()))
        if not rows or rows[0] != FRAMES_HEADER:
            raise DatasetError(f"episode {self.path}: frames.csv must start with the header {','.join(FRAMES_HEADER)}")
        body = rows[1:]
        values = np.empty((len(body), 3), dtype=np.float64)
        for i, row in enumerate(body):
            if len(row) != 3 or not _parses(row):
                raise DatasetError(f"episode {self.path}: frames.csv row {i + 2} is malformed: {','.join(row)!r}")
            values[i] = [float(x) for x in row]
        if not np.isfinite(values).all():
            bad = int(np.argwhere(~np.isfinite(values))[0, 0])
            raise DatasetError(f"episode {self.path}: frame {bad} has a NaN or infinite label")
        return values

    def _map(self, filename: str, dtype, frame_shape: tuple, n: int) -> np.ndarray:
        path = self.path / filename
        if not path.is_file():
            raise DatasetError(f"episode {self.path}: {filename} is missing")
        frame_bytes = int(np.prod(frame_shape)) * np.dtype(dtype).itemsize
        stored = path.stat().st_size // frame_bytes
        if stored < n:
            raise DatasetError(
                f"episode {self.path}: {filename} holds {stored} frames of shape {frame_shape} "
                f"but frames.csv lists {n}; the episode is truncated or its meta.json shapes are wrong"
            )
        if stored > n + 1:
            raise DatasetError(
                f"episode {self.path}: {filename} holds {stored} frames but frames.csv lists only {n}; "
                "the files do not belong together"
            )
        if n == 0:
            return np.zeros((0, *frame_shape), dtype=dtype)
        return np.memmap(path, dtype=dtype, mode="r", shape=(n, *frame_shape))


def _parses(row: list[str]) -> bool:
    try:
        [float(x) for x in row]
    except ValueError:
        return False
    return True


def list_episodes(root: str | Path) -> list[Episode]:
    """Open every episode of a dataset, checking each; raise DatasetError naming the first bad one."""
    root = Path(root)
    if not root.exists():
        raise DatasetError(f"dataset {root} does not exist")
    if not (root / "dataset.json").is_file():
        raise DatasetError(
            f"{root} is not a fusionnav dataset (no dataset.json); record one with 'fusionnav sim record'"
        )
    _check_marker(root)
    episode_dirs = (
        sorted(p for p in (root / "episodes").iterdir() if p.is_dir()) if (root / "episodes").is_dir() else []
    )
    episodes = [Episode(p) for p in episode_dirs]
    episodes = [e for e in episodes if len(e) > 0]
    if not episodes:
        raise DatasetError(f"dataset {root} holds no frames")
    return episodes
