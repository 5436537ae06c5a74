"""Episodes on disk: one format for every source (simulator, ROS recorder, bag import).

A dataset directory looks like::

    DATA/
      dataset.json                  # {"format": "fusionnav-episodes", "version": 1}
      episodes/
        <episode name>/
          meta.json                 # source, environment, intrinsics, depth scale, frame shapes, and
                                    # status: "recording" until the writer closes it, then "complete"
          color.u8                  # raw frames appended back to back, (H, W, 3) uint8 RGB
          depth.u16                 # raw frames appended back to back, (H, W) uint16, little endian
          frames.csv                # one committed row per frame: timestamp, angular, linear velocity
          view_rays.f32             # optional (simulator): per frame, the free distance along each
                                    # ray in view, float32 metres (meta.json's view_rays says which rays)

Why raw append-only files: a frame is written as two appends plus one CSV row, flushed at once,
so a recording killed at any moment keeps every frame whose row reached the disk (the row is
written last, so a row always points at complete images). An episode whose writer never closed
it (a killed process, a full disk) keeps `"status": "recording"` in its meta.json, and readers
refuse it: re-record it (`sim record` does so on a rerun), delete it, or keep the frames it holds
with `close_unfinished` (`fusionnav data close`).  Reading is a memory map: random
access costs one page fault, nothing is decoded, and a data set larger than RAM is paged in by
the OS only where the loader touches it.
"""

from __future__ import annotations

import csv
import logging
import math
import os
import re
import shutil
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from fusionnav import checks
from fusionnav.atomic import atomic_path, write_json_atomic, write_text_atomic
from fusionnav.errors import UserError

FORMAT_NAME = "fusionnav-episodes"
FORMAT_VERSION = 1
FRAMES_HEADER = ["timestamp_s", "angular_velocity_radps", "linear_velocity_mps"]
_EPISODE_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")
RECORDING, COMPLETE = "recording", "complete"  # an episode's status in its meta.json

log = logging.getLogger("fusionnav.data")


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
    status: str = COMPLETE  # RECORDING while a writer holds the episode open (files from before the field: complete)
    frames: int | None = None  # how many frames a closed episode holds (None in files from before the field)

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, raw: dict) -> EpisodeMeta:
        """The metadata of a meta.json; ValueError or UserError naming the first field that is wrong."""
        if not isinstance(raw, dict):
            raise ValueError(f"it holds a JSON {type(raw).__name__}, not an object")
        color_shape = checks.sizes(raw["color_shape"], "color_shape", length=3)
        depth_shape = checks.sizes(raw["depth_shape"], "depth_shape", length=2)
        if color_shape[2] != 3 or color_shape[:2] != depth_shape:
            raise ValueError(f"color_shape {list(color_shape)} must be (H, W, 3) and depth_shape (H, W) the same H, W")
        intr = raw.get("intrinsics")
        extra = raw.get("extra", {})
        if not isinstance(extra, dict) or not (intr is None or isinstance(intr, dict)):
            raise ValueError("extra and intrinsics must be JSON objects")
        status = checks.choice(raw.get("status", COMPLETE), "status", (RECORDING, COMPLETE))
        frames = raw.get("frames")
        return cls(
            source=str(raw["source"]),
            environment=str(raw["environment"]),
            family=str(raw["family"]),
            color_shape=color_shape,
            depth_shape=depth_shape,
            depth_scale_m=checks.number(raw.get("depth_scale_m", 0.001), "depth_scale_m", low=0, low_open=True),
            intrinsics=CameraIntrinsics(**intr) if intr else None,
            extra=dict(extra),
            view_rays=_view_rays(raw.get("view_rays")),
            status=status,
            frames=None if frames is None else checks.count(frames, "frames", minimum=0),
        )


def _view_rays(raw) -> dict | None:
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise ValueError(f"view_rays must be a JSON object, got {raw!r}")
    count, half_angle_deg, range_m = int(raw["count"]), float(raw["half_angle_deg"]), float(raw["range_m"])
    if count < 1 or not (0 < half_angle_deg < 90) or not (math.isfinite(range_m) and range_m > 0):
        raise ValueError(f"view_rays {raw} needs count >= 1, 0 < half_angle_deg < 90, range_m > 0")
    return {"count": count, "half_angle_deg": half_angle_deg, "range_m": range_m}


def init_dataset(root: str | Path) -> Path:
    """Create (or accept) a dataset directory and return its path."""
    root = Path(root)
    if root.exists() and not root.is_dir():
        raise DatasetError(f"{root} exists and is not a directory; choose a directory for the dataset")
    marker = root / checks.DATASET_MARKER
    if marker.exists():
        _check_marker(root)
    else:
        if root.exists() and any(p.name != "episodes" for p in root.iterdir()):
            raise DatasetError(f"{root} exists and is not a fusionnav dataset; choose an empty or new directory")
        (root / "episodes").mkdir(parents=True, exist_ok=True)
        write_json_atomic(marker, {"format": FORMAT_NAME, "version": FORMAT_VERSION})
    _episodes_dir(root).mkdir(exist_ok=True)
    return root


def _episodes_dir(root: Path) -> Path:
    episodes = root / "episodes"
    if episodes.exists() and not episodes.is_dir():
        raise DatasetError(f"{episodes} is not a directory; a dataset keeps its episodes in one")
    return episodes


def _check_marker(root: Path) -> None:
    marker = checks.read_json(root / checks.DATASET_MARKER, "dataset marker")
    if marker.get("format") != FORMAT_NAME:
        raise DatasetError(f"{root} is not a fusionnav dataset (dataset.json format is {marker.get('format')!r})")
    version = marker.get("version", 0)
    if isinstance(version, bool) or not isinstance(version, int):
        raise DatasetError(f"{root}/dataset.json has version {version!r}; it must be a whole number")
    if version > FORMAT_VERSION:
        raise DatasetError(f"{root} uses dataset format version {version}; upgrade fusionnav to read it")


def check_frame_size(root: Path, color_shape: tuple[int, int, int]) -> None:
    """A dataset holds frames of one size: refuse new (H, W, 3) frames whose size differs from an existing episode's."""
    for path in sorted(_episodes_dir(root).iterdir()):
        try:
            other = EpisodeMeta.from_json(checks.read_json(path / "meta.json", "episode metadata"))
        except (UserError, KeyError, TypeError, ValueError):
            continue  # a broken episode is reported by its readers
        if tuple(other.color_shape) != tuple(color_shape):
            height, width = other.color_shape[:2]
            raise DatasetError(
                f"{root} holds {height}x{width} (HxW) episodes, e.g. {path.name}, and these frames are "
                f"{color_shape[0]}x{color_shape[1]}; record them into another dataset"
            )
        return


class EpisodeWriter:
    """Append frames to a new episode; every `append` is on disk when it returns.

    Use as a context manager, or call `close()`: closing marks the episode complete in its meta.json.
    An episode left open (a killed process, an error such as a full disk) stays marked as recording,
    and readers refuse it.
    """

    def __init__(self, dataset_root: str | Path, name: str, meta: EpisodeMeta, fsync_every: int = 0):
        if not _EPISODE_NAME.match(name):
            raise DatasetError(f"episode name {name!r} may hold only letters, digits, '_', '-' and '.'")
        root = init_dataset(dataset_root)
        self.path = root / "episodes" / name
        if self.path.exists():
            raise DatasetError(f"episode {self.path} already exists; pick a new name or a new --out directory")
        check_frame_size(root, tuple(meta.color_shape))
        self.path.mkdir(parents=True)
        self.meta = replace(meta, status=RECORDING, frames=None)
        self._color_shape = tuple(meta.color_shape)
        self._depth_shape = tuple(meta.depth_shape)
        write_json_atomic(self.path / "meta.json", self.meta.to_json())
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
        try:
            _write_all(self._color, np.ascontiguousarray(color).tobytes())
            _write_all(self._depth, np.ascontiguousarray(depth, dtype="<u2").tobytes())
            if self._rays is not None:
                _write_all(self._rays, rays.tobytes())
            self._frames.write(f"{values[0]:.6f},{values[1]:.9g},{values[2]:.9g}\n")
            self._frames.flush()
        except OSError as err:  # a full disk: name the episode, which stays unfinished
            raise OSError(err.errno, err.strerror, str(self.path)) from err
        self.num_frames += 1
        if self._fsync_every and self.num_frames % self._fsync_every == 0:
            for handle in self._handles():
                os.fsync(handle.fileno())

    def _handles(self) -> list:
        return [h for h in (self._color, self._depth, self._rays, self._frames) if h is not None]

    def close(self, complete: bool = True) -> None:
        """Flush and close the files; with `complete`, mark the episode finished (its frame count in meta.json)."""
        if all(handle.closed for handle in self._handles()):
            return
        try:
            for handle in self._handles():
                if not handle.closed:
                    handle.flush()
                    os.fsync(handle.fileno())
        finally:
            for handle in self._handles():
                handle.close()
        if complete:
            self.meta = replace(self.meta, status=COMPLETE, frames=self.num_frames)
            write_json_atomic(self.path / "meta.json", self.meta.to_json())

    def __enter__(self) -> EpisodeWriter:
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self.close(complete=exc_type is None)


def _write_all(handle, data: bytes) -> None:
    """Write every byte to an unbuffered file: a short write (a disk filling up) is retried until it
    raises, so a frame is never left half on disk behind a row that lists it."""
    view = memoryview(data)
    while view:
        view = view[handle.write(view) :]


class Episode:
    """A checked, memory-mapped episode. `color[i]` is (H, W, 3) uint8, `depth[i]` (H, W) uint16;
    `view_rays_m[i]` (R,) float32 metres where the episode has view rays, else `view_rays_m` is None."""

    def __init__(self, path: str | Path, unfinished_ok: bool = False):
        self.path = Path(path)
        self.name = self.path.name
        meta_path = self.path / "meta.json"
        if not meta_path.exists():
            raise DatasetError(f"episode {self.path}: meta.json is missing")
        try:
            self.meta = EpisodeMeta.from_json(checks.read_json(meta_path, "episode metadata", expect=object))
        except (KeyError, TypeError, ValueError, UserError) as err:
            raise DatasetError(f"episode {self.path}: meta.json is invalid ({one_line_reason(err)})") from None
        labels = self._read_labels()
        if self.meta.status != COMPLETE and not unfinished_ok:
            raise DatasetError(
                f"episode {self.path} is unfinished (its recording stopped after {len(labels)} frames); "
                f"re-record it, delete it, or keep those frames with 'fusionnav data close {self.path.parent.parent}'"
            )
        if self.meta.frames is not None and self.meta.frames != len(labels):
            raise DatasetError(
                f"episode {self.path}: meta.json says {self.meta.frames} frames but frames.csv lists {len(labels)}"
            )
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
        if not frames_path.exists():
            raise DatasetError(f"episode {self.path}: frames.csv is missing")
        text = checks.read_text(frames_path, "episode labels")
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
        if not path.exists():
            raise DatasetError(f"episode {self.path}: {filename} is missing")
        checks.regular_file(path, "episode frames")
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


def close_unfinished(root: str | Path) -> dict[str, int]:
    """Mark every unfinished episode of a dataset complete with the frames it holds (the rows of
    frames.csv whose images are on disk; a cut row or image is dropped); returns {name: frames}."""
    root = Path(root)
    _check_marker(root)
    closed = {}
    for path in sorted(p for p in _episodes_dir(root).iterdir() if p.is_dir()):
        episode = Episode(path, unfinished_ok=True)
        if episode.meta.status == COMPLETE:
            continue
        n = len(episode)
        arrays = [episode.color, episode.depth] + ([episode.view_rays_m] if episode.view_rays_m is not None else [])
        for array, filename in zip(arrays, ("color.u8", "depth.u16", "view_rays.f32")):
            os.truncate(path / filename, n * array[0].nbytes if n else 0)  # first: a full disk gets room back
        text = checks.read_text(path / "frames.csv", "episode labels")
        rows = text.splitlines(keepends=True)[: n + 1]
        if len(rows) < len(text.splitlines(keepends=True)) or not text.endswith("\n"):
            write_text_atomic(path / "frames.csv", "".join(rows))
        write_json_atomic(path / "meta.json", replace(episode.meta, status=COMPLETE, frames=n).to_json())
        closed[path.name] = n
    return closed


def one_line_reason(err: Exception) -> str:
    """A parse error's reason; a KeyError's is the missing key."""
    return f"{err.args[0]!r} is missing" if isinstance(err, KeyError) and err.args else str(err)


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
    if not (root / checks.DATASET_MARKER).exists():
        raise DatasetError(
            f"{root} is not a fusionnav dataset (no dataset.json); record one with 'fusionnav sim record'"
        )
    _check_marker(root)
    episodes_dir = _episodes_dir(root)
    episode_dirs = sorted(p for p in episodes_dir.iterdir() if p.is_dir()) if episodes_dir.is_dir() else []
    episodes = [Episode(p) for p in episode_dirs]
    empty = [e.name for e in episodes if len(e) == 0]
    if empty:
        log.warning(
            f"fusionnav: warning: {root}: {len(empty)} episode(s) hold no frames and are left out: {', '.join(empty[:5])}"
        )
    episodes = [e for e in episodes if len(e) > 0]
    if not episodes:
        raise DatasetError(f"dataset {root} holds no frames")
    return episodes


def link_dataset(source: Path, target: Path) -> None:
    """A dataset directory whose files are hard links to `source`'s (episodes are append-only and
    never change once finished), or copies where the filesystem has no hard links."""

    def link(src, dst):
        try:
            os.link(src, dst)
        except OSError:
            shutil.copy2(src, dst)

    with atomic_path(target) as tmp:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.copytree(source, tmp, copy_function=link)
