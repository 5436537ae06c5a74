"""LeRobot datasets, both ways: fusionnav episodes to LeRobot's format v3.0 and back.

The layout is the one LeRobot 0.4 (`lerobot.datasets.lerobot_dataset`, CODEBASE_VERSION "v3.0") writes::

    DIR/
      meta/info.json                          # codebase_version, fps, features, paths, totals
      meta/stats.json                         # per feature: min, max, mean, std, count, q01..q99
      meta/tasks.parquet                      # the task text (pandas index) -> task_index
      meta/episodes/chunk-000/file-000.parquet  # one row per episode: length, where its rows and video are
      data/chunk-000/file-000.parquet         # one row per frame: action, depth PNG, indices, timestamp
      videos/observation.images.color/chunk-000/file-000.mp4   # every episode's color, back to back

What goes where:
- color is `observation.images.color`, a video: AV1 (libsvtav1), yuv420p, GOP 2, CRF 30, LeRobot's
  own defaults, so color comes back within the codec's error, not exactly;
- depth is `observation.images.depth`, an image feature, (H, W, 1): each frame a 16-bit grayscale
  PNG embedded in the data parquet, lossless, in depth units (`depth_scale_m` metres each; LeRobot's
  video path decodes to 8-bit RGB, so depth cannot be a video without losing it);
- `action` is (angular velocity rad/s, linear velocity m/s), float32, as LeRobot policies expect;
- `timestamp` is frame_index / fps, as LeRobot requires; the recorded timestamps and the labels in
  full float64 precision ride along as `fusionnav.*` columns, which make the round trip exact and
  which LeRobot policies ignore (they read only `observation.*` and `action`);
- intrinsics and depth scale are in `info.json` under "fusionnav", and each episode's whole
  meta.json (name, source, environment, view rays, ...) in its row of the episodes table.
"""

from __future__ import annotations

import io
import json
import math
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
from PIL import Image
from tqdm import tqdm

from fusionnav.atomic import atomic_path, write_json_atomic
from fusionnav.data.episodes import (
    CameraIntrinsics,
    DatasetError,
    Episode,
    EpisodeMeta,
    EpisodeWriter,
    init_dataset,
    list_episodes,
)
from fusionnav.data.inspect import frame_rate_hz

CODEBASE_VERSION = "v3.0"
COLOR_KEY = "observation.images.color"
DEPTH_KEY = "observation.images.depth"
ACTION_KEY = "action"
ACTION_NAMES = ["angular_velocity_radps", "linear_velocity_mps"]
# fusionnav's own columns: the labels and recorded timestamps in full precision, and the simulator's view rays
TIMESTAMP_KEY = "fusionnav.timestamp_s"
ANGULAR_KEY = "fusionnav.angular_velocity_radps"
LINEAR_KEY = "fusionnav.linear_velocity_mps"
VIEW_RAYS_KEY = "fusionnav.view_rays_m"
EPISODE_META_KEY = "fusionnav.episode"  # a column of the episodes table: {"name": ..., "meta": meta.json}
DEFAULT_TASK = "drive forward and avoid the obstacles"
ROBOT_TYPE = "fusionnav_diff_drive"

# LeRobot's file layout and defaults (lerobot/datasets/utils.py, video_utils.py)
CHUNKS_SIZE = 1000
DATA_FILE_MB = 100
VIDEO_FILE_MB = 200
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_CODEC = "libsvtav1"
VIDEO_OPTIONS = {"g": "2", "crf": "30", "preset": "12"}
QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
IMAGE_NAMES = ["height", "width", "channels"]
DEFAULT_FEATURES = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}


@dataclass
class Summary:
    """What an export or import did: episodes, frames, seconds it took."""

    episodes: int
    frames: int
    seconds: float

    def rate(self) -> str:
        return f"{self.frames / self.seconds:.0f} frames/s" if self.seconds > 0 else "instant"


# ---------------------------------------------------------------- export


def export_lerobot(
    data_dir: str | Path,
    out_dir: str | Path,
    fps: int | None = None,
    task: str = DEFAULT_TASK,
    progress: bool = True,
) -> Summary:
    """Write the fusionnav dataset `data_dir` as a LeRobot v3.0 dataset in `out_dir` (new or empty).

    `fps` (Hz) defaults to the episodes' median frame rate, rounded. Everything is written beside
    `out_dir` and renamed into place at the end, so a failed export leaves nothing behind.
    """
    start = time.monotonic()
    out_dir = Path(out_dir)
    if out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise DatasetError(f"{out_dir} exists and is not empty; choose a new --out directory")
    episodes = list_episodes(data_dir)
    color_shape, depth_shape, depth_scale_m = _common_shape(episodes)
    fps = fps or max(1, round(float(np.median([frame_rate_hz(e) or 1.0 for e in episodes]))))
    rays = episodes[0].meta.view_rays
    if any(e.meta.view_rays != rays for e in episodes):
        rays = None  # episodes disagree on their rays: leave the rays out rather than mix them
    features = _features(color_shape, depth_shape, rays)
    with atomic_path(out_dir, f".{out_dir.name}.partial") as tmp:
        shutil.rmtree(tmp, ignore_errors=True)  # a killed export's leftovers
        writer = _LeRobotWriter(tmp, fps, features, task)
        for episode in tqdm(episodes, desc="export", unit="episode", disable=not progress):
            writer.add_episode(episode, with_rays=rays is not None)
        writer.finish(_camera_block(episodes, depth_scale_m))
    return Summary(len(episodes), sum(len(e) for e in episodes), time.monotonic() - start)


def _common_shape(episodes: list[Episode]) -> tuple[tuple, tuple, float]:
    first = episodes[0].meta
    for episode in episodes[1:]:
        meta = episode.meta
        if (tuple(meta.color_shape), tuple(meta.depth_shape)) != (tuple(first.color_shape), tuple(first.depth_shape)):
            raise DatasetError(
                f"episode {episode.name} has color {tuple(meta.color_shape)} and depth {tuple(meta.depth_shape)} but "
                f"{episodes[0].name} has {tuple(first.color_shape)} and {tuple(first.depth_shape)}; a LeRobot dataset "
                "holds one image size: export each size on its own"
            )
        if meta.depth_scale_m != first.depth_scale_m:
            raise DatasetError(
                f"episode {episode.name} stores depth in units of {meta.depth_scale_m} m but {episodes[0].name} in "
                f"{first.depth_scale_m} m; a LeRobot dataset holds one depth unit: export them separately"
            )
    return tuple(first.color_shape), tuple(first.depth_shape), float(first.depth_scale_m)


def _camera_block(episodes: list[Episode], depth_scale_m: float) -> dict:
    intrinsics = {json.dumps(e.meta.to_json()["intrinsics"], sort_keys=True) for e in episodes}
    shared = episodes[0].meta.to_json()["intrinsics"] if len(intrinsics) == 1 else None
    return {
        "format_version": 1,
        "depth_scale_m": depth_scale_m,
        "depth_unit": f"{DEPTH_KEY} holds uint16 values; metres = value * depth_scale_m; 0 = no reading",
        "intrinsics": shared,  # null when episodes differ: each episode's own is in the episodes table
    }


def _features(color_shape: tuple, depth_shape: tuple, rays: dict | None) -> dict:
    features = {
        COLOR_KEY: {"dtype": "video", "shape": list(color_shape), "names": IMAGE_NAMES},
        DEPTH_KEY: {"dtype": "image", "shape": [*depth_shape, 1], "names": IMAGE_NAMES},
        ACTION_KEY: {"dtype": "float32", "shape": [2], "names": ACTION_NAMES},
        TIMESTAMP_KEY: {"dtype": "float64", "shape": [1], "names": None},
        ANGULAR_KEY: {"dtype": "float64", "shape": [1], "names": None},
        LINEAR_KEY: {"dtype": "float64", "shape": [1], "names": None},
    }
    if rays:
        features[VIEW_RAYS_KEY] = {"dtype": "float32", "shape": [rays["count"]], "names": None}
    return {**features, **DEFAULT_FEATURES}


class _RollingFile:
    """LeRobot's chunk-NNN/file-NNN numbering: a new file once the current one passes `limit_mb`."""

    def __init__(self, limit_mb: int):
        self.chunk_index, self.file_index, self.limit_bytes = 0, 0, limit_mb * 1024 * 1024

    def advance(self) -> None:
        self.file_index += 1
        if self.file_index == CHUNKS_SIZE:
            self.chunk_index, self.file_index = self.chunk_index + 1, 0


class _LeRobotWriter:
    """Appends episodes to one LeRobot dataset directory: parquet rows, MP4 frames, episode rows, stats."""

    def __init__(self, root: Path, fps: int, features: dict, task: str):
        self.root, self.fps, self.features, self.task = root, fps, features, task
        self.schema = self._schema()
        self.data_file, self.video_file = _RollingFile(DATA_FILE_MB), _RollingFile(VIDEO_FILE_MB)
        self._parquet = None
        self._container = None
        self._video_frames = self._video_bytes = 0  # frames and encoded bytes in the open video file
        self.episode_rows: list[dict] = []
        self.episode_stats: list[dict] = []
        self.total_frames = 0

    def _schema(self):
        columns = []
        for key, feature in self.features.items():
            if feature["dtype"] == "video":
                continue
            if feature["dtype"] == "image":
                kind = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
            elif feature["shape"] == [1]:
                kind = pa.from_numpy_dtype(np.dtype(feature["dtype"]))
            else:
                kind = pa.list_(pa.from_numpy_dtype(np.dtype(feature["dtype"])), feature["shape"][0])
            columns.append(pa.field(key, kind))
        return pa.schema(
            columns, metadata={"huggingface": json.dumps({"info": {"features": _hf_features(self.features)}})}
        )

    def add_episode(self, episode: Episode, with_rays: bool) -> None:
        n, index = len(episode), len(self.episode_rows)
        frame_index = np.arange(n, dtype=np.int64)
        action = np.stack([episode.angular_velocity_radps, episode.linear_velocity_mps], axis=1).astype(np.float32)
        columns = {
            DEPTH_KEY: [{"bytes": _png(episode.depth[i]), "path": None} for i in range(n)],
            ACTION_KEY: action,
            TIMESTAMP_KEY: episode.timestamps_s,
            ANGULAR_KEY: episode.angular_velocity_radps,
            LINEAR_KEY: episode.linear_velocity_mps,
            "timestamp": (frame_index / self.fps).astype(np.float32),
            "frame_index": frame_index,
            "episode_index": np.full(n, index, dtype=np.int64),
            "index": self.total_frames + frame_index,
            "task_index": np.zeros(n, dtype=np.int64),
        }
        if with_rays:
            columns[VIEW_RAYS_KEY] = np.asarray(episode.view_rays_m, dtype=np.float32)
        row = {
            "episode_index": index,
            "tasks": [self.task],
            "length": n,
            **self._write_rows(columns),
            **self._write_video(episode),
            "meta/episodes/chunk_index": 0,
            "meta/episodes/file_index": 0,
            EPISODE_META_KEY: json.dumps({"name": episode.name, "meta": episode.meta.to_json()}),
        }
        stats = {key: _stats(values) for key, values in columns.items() if key != DEPTH_KEY}
        stats[DEPTH_KEY] = _image_stats(episode.depth[..., None], scale=1.0)  # depth units, as LeRobot loads them
        stats[COLOR_KEY] = _image_stats(episode.color, scale=255.0)  # [0, 1], as LeRobot loads video frames
        self.episode_stats.append(stats)
        row.update({f"stats/{key}/{name}": value.tolist() for key, s in stats.items() for name, value in s.items()})
        self.episode_rows.append(row)
        self.total_frames += n

    def _write_rows(self, columns: dict) -> dict:
        arrays = []
        for field in self.schema:
            values = columns[field.name]
            if pa.types.is_fixed_size_list(field.type):
                flat = np.ascontiguousarray(values).reshape(-1)
                arrays.append(
                    pa.FixedSizeListArray.from_arrays(pa.array(flat, field.type.value_type), field.type.list_size)
                )
            else:
                arrays.append(pa.array(values, field.type))
        table = pa.Table.from_arrays(arrays, schema=self.schema)
        path = self.root / DATA_PATH.format(**vars(self.data_file))
        if self._parquet is not None and path.stat().st_size >= self.data_file.limit_bytes:
            self._parquet.close()
            self._parquet = None
            self.data_file.advance()
            path = self.root / DATA_PATH.format(**vars(self.data_file))
        if self._parquet is None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._parquet = pq.ParquetWriter(path, self.schema, compression="snappy")
        self._parquet.write_table(table)
        start = self.total_frames
        return {
            "data/chunk_index": self.data_file.chunk_index,
            "data/file_index": self.data_file.file_index,
            "dataset_from_index": start,
            "dataset_to_index": start + table.num_rows,
        }

    def _write_video(self, episode: Episode) -> dict:
        path = self.root / VIDEO_PATH.format(video_key=COLOR_KEY, **vars(self.video_file))
        if self._container is not None and self._video_bytes >= self.video_file.limit_bytes:
            self._close_video()
            self.video_file.advance()
            path = self.root / VIDEO_PATH.format(video_key=COLOR_KEY, **vars(self.video_file))
        if self._container is None:
            path.parent.mkdir(parents=True, exist_ok=True)
            os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints a banner per file unless told errors only
            self._container = av.open(str(path), "w")
            height, width, _ = self.features[COLOR_KEY]["shape"]
            self._stream = self._container.add_stream(VIDEO_CODEC, self.fps, options=dict(VIDEO_OPTIONS))
            self._stream.pix_fmt, self._stream.width, self._stream.height = "yuv420p", width, height
            self._video_frames = self._video_bytes = 0
        first = self._video_frames
        for color in episode.color:
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(color), format="rgb24")
            frame.pts = self._video_frames
            packets = self._stream.encode(frame)
            self._video_bytes += sum(packet.size for packet in packets)
            self._container.mux(packets)
            self._video_frames += 1
        prefix = f"videos/{COLOR_KEY}"
        return {
            f"{prefix}/chunk_index": self.video_file.chunk_index,
            f"{prefix}/file_index": self.video_file.file_index,
            f"{prefix}/from_timestamp": first / self.fps,
            f"{prefix}/to_timestamp": self._video_frames / self.fps,
        }

    def _close_video(self) -> None:
        self._container.mux(self._stream.encode())
        self._container.close()
        self._container = None

    def finish(self, camera: dict) -> None:
        self._parquet.close()
        self._close_video()
        episodes_path = self.root / EPISODES_PATH.format(chunk_index=0, file_index=0)
        episodes_path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.Table.from_pylist(self.episode_rows), episodes_path)
        pq.write_table(_tasks_table([self.task]), self.root / "meta" / "tasks.parquet")
        stats = {key: _aggregate([s[key] for s in self.episode_stats]) for key in self.episode_stats[0]}
        write_json_atomic(self.root / "meta" / "stats.json", stats, indent=4)
        features = json.loads(json.dumps(self.features))
        features[COLOR_KEY]["info"] = video_info(
            self.root / VIDEO_PATH.format(video_key=COLOR_KEY, chunk_index=0, file_index=0)
        )
        info = {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": ROBOT_TYPE,
            "total_episodes": len(self.episode_rows),
            "total_frames": self.total_frames,
            "total_tasks": 1,
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": DATA_FILE_MB,
            "video_files_size_in_mb": VIDEO_FILE_MB,
            "fps": self.fps,
            "splits": {"train": f"0:{len(self.episode_rows)}"},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH,
            "features": features,
            "fusionnav": camera,
        }
        write_json_atomic(self.root / "meta" / "info.json", info, indent=4)


def _hf_features(features: dict) -> dict:
    """The `datasets` library's description of the parquet columns (what LeRobot's writer stores in the schema)."""
    described = {}
    for key, feature in features.items():
        if feature["dtype"] == "video":
            continue
        if feature["dtype"] == "image":
            described[key] = {"_type": "Image"}
        elif feature["shape"] == [1]:
            described[key] = {"dtype": feature["dtype"], "_type": "Value"}
        else:
            value = {"dtype": feature["dtype"], "_type": "Value"}
            described[key] = {"feature": value, "length": feature["shape"][0], "_type": "Sequence"}
    return described


def _tasks_table(tasks: list[str]):
    """meta/tasks.parquet as pandas writes a DataFrame indexed by task text (LeRobot reads it with pandas)."""
    pandas_meta = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [
            {"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object", "metadata": None}
        ],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": None,
                "field_name": "__index_level_0__",
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    schema = pa.schema(
        [("task_index", pa.int64()), ("__index_level_0__", pa.string())], metadata={"pandas": json.dumps(pandas_meta)}
    )
    return pa.Table.from_pydict({"task_index": list(range(len(tasks))), "__index_level_0__": tasks}, schema=schema)


def video_info(path: Path) -> dict:
    """The `info` LeRobot keeps for a video feature (lerobot.datasets.video_utils.get_video_info)."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        return {
            "video.height": stream.height,
            "video.width": stream.width,
            "video.codec": stream.codec.canonical_name,
            "video.pix_fmt": stream.pix_fmt,
            "video.is_depth_map": False,
            "video.fps": int(stream.base_rate),
            "video.channels": 3,
            "has_audio": bool(container.streams.audio),
        }


def _png(depth: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(depth, dtype=np.uint16)).save(buffer, format="PNG", compress_level=1)
    return buffer.getvalue()


def _stats(values: np.ndarray) -> dict:
    """LeRobot's per-feature statistics over frames (axis 0); scalars keep a length-1 axis."""
    values = np.asarray(values, dtype=np.float64)
    values = values[:, None] if values.ndim == 1 else values
    stats = {
        "min": values.min(axis=0),
        "max": values.max(axis=0),
        "mean": values.mean(axis=0),
        "std": values.std(axis=0),
        "count": np.array([len(values)]),
    }
    stats.update({name: np.quantile(values, q, axis=0) for name, q in QUANTILES.items()})
    return stats


def _image_stats(frames: np.ndarray, scale: float) -> dict:
    """Per-channel statistics of (N, H, W, C) integer frames, shaped (C, 1, 1), over up to 100 evenly spaced
    frames thinned to about 150 pixels a side, as LeRobot samples them (divided by `scale`). Exact, from each
    channel's histogram of pixel values."""
    picked = np.unique(np.linspace(0, len(frames) - 1, min(len(frames), 100)).round().astype(int))
    step = max(1, max(frames.shape[1:3]) // 150) if max(frames.shape[1:3]) >= 300 else 1
    pixels = np.asarray(frames[picked][:, ::step, ::step]).reshape(-1, frames.shape[-1])
    per_channel = []
    for channel in pixels.T:
        counts = np.bincount(channel)
        values = np.nonzero(counts)[0]
        weights = counts[values] / channel.size
        mean = float((values * weights).sum())
        cumulative = np.cumsum(weights)
        stats = {
            "min": values[0],
            "max": values[-1],
            "mean": mean,
            "std": float(np.sqrt((weights * (values - mean) ** 2).sum())),
        }
        stats.update({name: values[np.searchsorted(cumulative, q)] for name, q in QUANTILES.items()})
        per_channel.append(stats)
    stats = {
        name: np.array([c[name] for c in per_channel], dtype=np.float64).reshape(-1, 1, 1) / scale
        for name in per_channel[0]
    }
    stats["count"] = np.array([len(picked)])
    return stats


def _aggregate(per_episode: list[dict]) -> dict:
    """Dataset statistics from episode statistics, as lerobot.datasets.compute_stats.aggregate_feature_stats does."""
    counts = np.array([s["count"][0] for s in per_episode], dtype=np.float64)
    means = np.stack([s["mean"] for s in per_episode])
    weights = counts.reshape(-1, *([1] * (means.ndim - 1)))
    mean = (means * weights).sum(axis=0) / counts.sum()
    variance = ((np.stack([s["std"] for s in per_episode]) ** 2 + (means - mean) ** 2) * weights).sum(
        axis=0
    ) / counts.sum()
    stats = {
        "min": np.min([s["min"] for s in per_episode], axis=0).tolist(),
        "max": np.max([s["max"] for s in per_episode], axis=0).tolist(),
        "mean": mean.tolist(),
        "std": np.sqrt(variance).tolist(),
        "count": [int(counts.sum())],
    }
    for name in QUANTILES:
        stats[name] = ((np.stack([s[name] for s in per_episode]) * weights).sum(axis=0) / counts.sum()).tolist()
    return stats


# ---------------------------------------------------------------- import


@dataclass
class _Source:
    """A checked LeRobot dataset: its info.json, episode rows and where each feature lives."""

    root: Path
    info: dict
    episodes: list[dict]
    color_key: str
    depth_key: str

    @property
    def fps(self) -> int:
        return int(self.info["fps"])


def read_lerobot(root: str | Path, color_key: str = COLOR_KEY, depth_key: str = DEPTH_KEY) -> _Source:
    """Open and check a LeRobot v3 dataset directory; raise DatasetError saying what is wrong."""
    root = Path(root)
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise DatasetError(f"{root} is not a LeRobot dataset (no meta/info.json)")
    try:
        info = json.loads(info_path.read_text())
        version, features, fps = str(info["codebase_version"]), info["features"], int(info["fps"])
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
        raise DatasetError(f"{info_path} is unreadable or lacks codebase_version, fps or features ({err})") from None
    if not version.startswith("v3."):
        advice = (
            "convert it with LeRobot's lerobot.datasets.v30.convert_dataset_v21_to_v30 first"
            if version.startswith("v2.")
            else "this fusionnav reads LeRobot format v3.x"
        )
        raise DatasetError(f"{root} is a LeRobot dataset of codebase_version {version}; {advice}")
    if fps < 1:
        raise DatasetError(f"{info_path} gives fps {fps}; it must be a positive number of frames per second")
    for key, kinds in ((color_key, ("video", "image")), (depth_key, ("image",)), (ACTION_KEY, ("float32", "float64"))):
        if key not in features:
            raise DatasetError(
                f"{root} has no feature {key!r} (it has {', '.join(sorted(features))}); "
                "pass --color-key / --depth-key to name the camera features"
            )
        if features[key].get("dtype") not in kinds:
            raise DatasetError(
                f"feature {key!r} of {root} is a {features[key].get('dtype')}, not a {' or '.join(kinds)}"
            )
    if list(features[color_key]["shape"])[-1] != 3:
        raise DatasetError(f"feature {color_key!r} of {root} has shape {features[color_key]['shape']}, not (H, W, 3)")
    names = features[ACTION_KEY].get("names") or []
    if not set(ACTION_NAMES) <= set(names):
        raise DatasetError(
            f"the action of {root} is named {names}; fusionnav needs {' and '.join(ACTION_NAMES)} among its names"
        )
    episode_files = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
    if not episode_files:
        raise DatasetError(f"{root} has no episode table (meta/episodes/chunk-*/file-*.parquet)")
    try:
        rows = [row for path in episode_files for row in pq.read_table(path).to_pylist()]
    except OSError as err:
        raise DatasetError(f"the episode table of {root} is unreadable ({err})") from None
    needed = ["episode_index", "length", "data/chunk_index", "data/file_index", "dataset_from_index"]
    if features[color_key]["dtype"] == "video":
        needed += [f"videos/{color_key}/{name}" for name in ("chunk_index", "file_index", "from_timestamp")]
    missing = [name for name in needed if name not in rows[0]] if rows else ["(no episodes)"]
    if missing:
        raise DatasetError(f"the episode table of {root} lacks {', '.join(missing)}")
    rows.sort(key=lambda row: row["episode_index"])
    return _Source(root, info, rows, color_key, depth_key)


def import_lerobot(
    lerobot_dir: str | Path,
    data_dir: str | Path,
    color_key: str = COLOR_KEY,
    depth_key: str = DEPTH_KEY,
    prefix: str = "",
    depth_scale_m: float | None = None,
    progress: bool = True,
) -> Summary:
    """Write the episodes of a LeRobot v3 dataset into the fusionnav dataset `data_dir` (new, or gaining episodes).

    Episodes keep the names fusionnav exported them under (else `episode_NNNNNN`), after `prefix`.
    Nothing reaches `data_dir` unless every episode reads cleanly: they are written beside it first.
    """
    start = time.monotonic()
    source = read_lerobot(lerobot_dir, color_key, depth_key)
    data_dir = Path(data_dir)
    if data_dir.exists():
        init_dataset(data_dir)  # refuse a directory that is not a fusionnav dataset before reading anything
    names = [prefix + _episode_name(row) for row in source.episodes]
    taken = [n for n in names if (data_dir / "episodes" / n).exists()]
    if taken:
        raise DatasetError(
            f"{data_dir} already holds episode {', '.join(taken[:3])} (imported before?); pass --prefix to import under new names"
        )
    staging = data_dir.with_name(f".{data_dir.name}.importing")
    shutil.rmtree(staging, ignore_errors=True)
    try:
        frames = 0
        readers = _FrameReaders(source)
        for row, name in tqdm(
            list(zip(source.episodes, names, strict=True)), desc="import", unit="episode", disable=not progress
        ):
            frames += _import_episode(source, readers, row, staging, name, depth_scale_m)
        readers.close()
        root = init_dataset(data_dir)
        for name in names:
            os.replace(staging / "episodes" / name, root / "episodes" / name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return Summary(len(names), frames, time.monotonic() - start)


def _episode_name(row: dict) -> str:
    raw = row.get(EPISODE_META_KEY)
    return json.loads(raw)["name"] if raw else f"episode_{row['episode_index']:06d}"


def _import_episode(source: _Source, readers, row: dict, staging: Path, name: str, depth_scale_m: float | None) -> int:
    n, where = int(row["length"]), f"episode {row['episode_index']} of {source.root}"
    table = readers.rows(row)
    if table.num_rows != n or table.column("frame_index").to_pylist() != list(range(n)):
        raise DatasetError(f"{where}: its {table.num_rows} data rows are not frames 0 to {n - 1} in order")
    columns = set(table.column_names)
    if TIMESTAMP_KEY in columns:
        timestamps = table.column(TIMESTAMP_KEY).to_numpy()
        angular, linear = table.column(ANGULAR_KEY).to_numpy(), table.column(LINEAR_KEY).to_numpy()
    else:
        timestamps = table.column("timestamp").to_numpy().astype(np.float64)
        action = np.asarray(table.column(ACTION_KEY).to_pylist(), dtype=np.float64)
        action_names = source.info["features"][ACTION_KEY]["names"]
        angular, linear = (action[:, action_names.index(label)] for label in ACTION_NAMES)
    rays = np.asarray(table.column(VIEW_RAYS_KEY).to_pylist(), dtype=np.float32) if VIEW_RAYS_KEY in columns else None
    depth = [_depth_from_png(cell, where) for cell in table.column(source.depth_key).to_pylist()]
    color = readers.color(row, table)
    meta = _episode_meta(source, row, depth_scale_m)
    if rays is None and meta.view_rays is not None:
        meta.view_rays = None
    with EpisodeWriter(staging, name, meta) as writer:
        for i in range(n):
            writer.append(color[i], depth[i], angular[i], linear[i], timestamps[i], None if rays is None else rays[i])
    return n


def _episode_meta(source: _Source, row: dict, depth_scale_m: float | None) -> EpisodeMeta:
    raw = row.get(EPISODE_META_KEY)
    if raw:
        meta = EpisodeMeta.from_json(json.loads(raw)["meta"])
        if depth_scale_m is not None:
            meta.depth_scale_m = depth_scale_m
        return meta
    camera = source.info.get("fusionnav") or {}
    intrinsics = camera.get("intrinsics")
    features = source.info["features"]
    return EpisodeMeta(
        source="lerobot",
        environment=source.root.name,
        family="real",
        color_shape=tuple(features[source.color_key]["shape"]),
        depth_shape=tuple(features[source.depth_key]["shape"][:2]),
        depth_scale_m=depth_scale_m or float(camera.get("depth_scale_m", 0.001)),
        intrinsics=CameraIntrinsics(**intrinsics) if intrinsics else None,
        extra={"lerobot_dataset": str(source.root), "lerobot_episode_index": int(row["episode_index"])},
    )


def _depth_from_png(cell, where: str) -> np.ndarray:
    if not cell or not cell.get("bytes"):
        raise DatasetError(f"{where}: a depth cell holds no embedded image bytes")
    image = Image.open(io.BytesIO(cell["bytes"]))
    if image.mode not in ("I;16", "I;16B", "I"):
        raise DatasetError(
            f"{where}: depth is stored as {image.mode} images; fusionnav needs 16-bit depth (mode I;16), 8-bit depth is lossy"
        )
    depth = np.asarray(image)
    if depth.min(initial=0) < 0 or depth.max(initial=0) > 65535:
        raise DatasetError(f"{where}: depth values run outside 0..65535")
    return depth.astype(np.uint16)


def _color_from_png(cell) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(cell["bytes"])).convert("RGB"))


class _FrameReaders:
    """Reads one data parquet file, and decodes one video file, at a time; episodes come in file order."""

    def __init__(self, source: _Source):
        self.source = source
        self._table_path, self._table = None, None
        self._video_path, self._video = None, None

    def rows(self, row: dict):
        path = self.source.root / self.source.info.get("data_path", DATA_PATH).format(
            chunk_index=row["data/chunk_index"], file_index=row["data/file_index"]
        )
        if path != self._table_path:
            if not path.is_file():
                raise DatasetError(f"episode {row['episode_index']} of {self.source.root}: {path} is missing")
            self._table_path, self._table = path, pq.read_table(path)
        table = self._table
        mask = pc.equal(table.column("episode_index"), row["episode_index"])
        return table.filter(mask)

    def color(self, row: dict, table) -> list[np.ndarray]:
        key, where = self.source.color_key, f"episode {row['episode_index']} of {self.source.root}"
        if self.source.info["features"][key]["dtype"] == "image":
            return [_color_from_png(cell) for cell in table.column(key).to_pylist()]
        path = self.source.root / self.source.info.get("video_path", VIDEO_PATH).format(
            video_key=key, chunk_index=row[f"videos/{key}/chunk_index"], file_index=row[f"videos/{key}/file_index"]
        )
        if path != self._video_path:
            self.close()
            if not path.is_file():
                raise DatasetError(f"{where}: its video {path} is missing")
            self._video_path, self._video = path, _VideoFrames(path)
        fps, start = self.source.fps, float(row[f"videos/{key}/from_timestamp"])
        times = start + np.asarray(table.column("timestamp").to_numpy(), dtype=np.float64)
        frames = [self._video.at(t, tolerance_s=0.5 / fps) for t in times]
        if any(frame is None for frame in frames):
            missing = int(np.argmax([frame is None for frame in frames]))
            raise DatasetError(
                f"{where}: its video {path} has no frame for frame {missing} (at {times[missing]:.3f} s)"
            )
        return frames

    def close(self) -> None:
        if self._video is not None:
            self._video.close()
            self._video_path, self._video = None, None


class _VideoFrames:
    """Decodes a video forwards once, handing out the RGB frame nearest each (increasing) time asked for."""

    def __init__(self, path: Path):
        try:
            self._container = av.open(str(path))
            self._frames = self._container.decode(self._container.streams.video[0])
        except (av.error.FFmpegError, IndexError) as err:
            raise DatasetError(f"{path} is not a readable video ({err})") from None
        self._current = None  # (time s, frame)

    def at(self, time_s: float, tolerance_s: float) -> np.ndarray | None:
        while self._current is None or self._current[0] < time_s - tolerance_s:
            frame = next(self._frames, None)
            if frame is None:
                return None
            self._current = (float(frame.time), frame)
        if abs(self._current[0] - time_s) > tolerance_s or math.isnan(self._current[0]):
            return None
        return self._current[1].to_ndarray(format="rgb24")

    def close(self) -> None:
        self._container.close()
