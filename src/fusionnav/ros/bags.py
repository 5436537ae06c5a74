"""ROS bags -> episodes: ROS 1 `.bag`, ROS 2 sqlite3 and mcap, read by rosbags (no ROS install).

Each bag becomes one episode, in two passes:

1. `scan_bag` reads every message on the chosen topics, checks their types, image encodings
   and sizes, and plans the frames with the pairing rule of `fusionnav.ros.pairing` (color and
   depth matched by header stamp, each pair labelled with the most recent fresh command by
   record time). It writes nothing; a bag with missing topics, unreadable messages or no pairs
   raises UserError saying what the bag holds.
2. `write_episode` decodes the planned images and appends them to an episode built in a
   staging directory inside the dataset, renamed into `episodes/` only when complete, so an
   interrupted import leaves the dataset exactly as it was.

`import_bags` scans every bag before it writes any, and refuses episode names already taken.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from fusionnav import checks
from fusionnav.data.episodes import (
    CameraIntrinsics,
    DatasetError,
    EpisodeMeta,
    EpisodeWriter,
    check_frame_size,
    init_dataset,
)
from fusionnav.errors import UserError
from fusionnav.ros.images import (
    ImageError,
    camera_info_to_intrinsics,
    color_to_rgb,
    depth_to_millimetres,
    is_compressed,
)
from fusionnav.ros.pairing import (
    DEFAULT_MAX_COMMAND_AGE_S,
    DEFAULT_SLOP_S,
    Command,
    CommandHistory,
    FrameCounts,
    match_color_depth,
    nearest_offset_s,
    twist_to_command,
)
from fusionnav.ros.topics import OPTION_FOR_ROLE, CameraTopics, check_topic_type

BAG_FILE_SUFFIXES = (".bag", ".db3", ".mcap")


@dataclass
class ImportOptions:
    """How to turn a bag into an episode."""

    topics: CameraTopics = field(default_factory=CameraTopics)
    max_command_age_s: float = DEFAULT_MAX_COMMAND_AGE_S
    slop_s: float = DEFAULT_SLOP_S  # color/depth header stamps may differ by this much
    environment: str | None = None  # free text stored with the episode; default: the bag's name
    family: str = "real"


@dataclass
class PlannedFrame:
    """One frame to write: which color and depth messages (by position in the bag) and its label."""

    color_ordinal: int
    depth_ordinal: int
    timestamp_s: float  # the color image's header stamp
    command: Command


@dataclass
class BagScan:
    """What one bag holds on the chosen topics, and the frames it will give."""

    path: Path
    options: ImportOptions
    topic_roles: dict[str, str]  # topic -> role, the topics both passes read
    counts: FrameCounts
    frames: list[PlannedFrame]
    color_shape: tuple[int, int, int]
    depth_shape: tuple[int, int]
    encodings: dict[str, str]  # role -> encoding or compressed format
    intrinsics: CameraIntrinsics | None
    duration_s: float

    def describe(self) -> str:
        topics = self.options.topics
        info = (
            f"intrinsics from {topics.camera_info}"
            if self.intrinsics
            else f"no intrinsics (no usable camera_info on {topics.camera_info or '(none)'})"
        )
        height, width = self.depth_shape
        plan = replace(self.counts, written=len(self.frames)).describe(self.options.max_command_age_s, "to import")
        return (
            f"{self.path}: {self.counts.color} color ({self.encodings['color']}), "
            f"{self.counts.depth} depth ({self.encodings['depth']}, {width}x{height}) and "
            f"{self.counts.commands} commands over {self.duration_s:.1f} s, {info}; {plan}"
        )


def episode_name_for(bag: str | Path, prefix: str = "") -> str:
    """Episode name from a bag path: `run_3.bag`, `run_3/` (ROS 2) and `run_3.mcap` give `run_3`."""
    path = Path(bag)
    stem = path.name if path.is_dir() else path.stem
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", prefix + stem).strip("._") or "bag"
    return name


@contextlib.contextmanager
def _opened(path: Path):
    """An open rosbags AnyReader; UserError for anything that is not a readable bag."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    if not path.exists():
        raise UserError(f"{path} does not exist")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        raise UserError(f"{path} is a directory but not a ROS 2 bag (it has no metadata.yaml)")
    if not path.is_dir():
        checks.regular_file(path, "bag")
    if path.suffix == ".active":
        raise UserError(
            f"{path} is an unfinished recording (rosbag record did not close it); "
            f"'rosbag reindex {path}' can recover it, then rename it to end in .bag"
        )
    if path.is_file() and path.suffix not in BAG_FILE_SUFFIXES:
        raise UserError(f"{path} is not a ROS bag: pass a ROS 1 .bag file, a ROS 2 bag directory, or a .db3/.mcap file")
    reader = AnyReader([path], default_typestore=get_typestore(Stores.LATEST))
    try:
        reader.open()
    except Exception as err:  # rosbags raises many kinds on foreign or damaged files
        hint = "; if it was cut short, 'rosbag reindex' may recover it" if path.suffix == ".bag" else ""
        raise UserError(f"{path} is not a readable ROS bag ({err}){hint}") from None
    try:
        yield reader
    finally:
        reader.close()


def _topic_listing(found: dict[str, tuple[str | None, int]]) -> str:
    if not found:
        return "it holds no topics"
    return "it holds " + ", ".join(
        f"{topic} ({msgtype or 'mixed types'}, {count})" for topic, (msgtype, count) in sorted(found.items())
    )


def _check_topics(path: Path, topics: CameraTopics, found: dict[str, tuple[str | None, int]]) -> dict[str, str]:
    """topic -> role for the topics to read; raise UserError for a missing or mistyped one."""
    wanted = {}
    for role, topic in topics.by_role().items():
        msgtype, count = found.get(topic, (None, 0))
        if count == 0:
            if role == "camera_info":
                continue  # optional: the episode then has no intrinsics
            raise UserError(
                f"{path} has no messages on the {role} topic {topic}; {_topic_listing(found)}; "
                f"pass {OPTION_FOR_ROLE[role]}"
            )
        try:
            check_topic_type(role, topic, msgtype or "mixed types")
        except UserError as err:
            raise UserError(f"{path}: {err}") from None
        wanted[topic] = role
    return wanted


def _stamp_s(msg) -> float:
    stamp = msg.header.stamp
    return stamp.sec + stamp.nanosec * 1e-9


def _decode(role: str, msg) -> np.ndarray:
    return color_to_rgb(msg) if role == "color" else depth_to_millimetres(msg)


@dataclass
class _SeenImages:
    """The scan's record of one image topic."""

    ordinals: list[int] = field(default_factory=list)
    stamps_s: list[float] = field(default_factory=list)
    received_s: list[float] = field(default_factory=list)
    shapes: list[tuple[int, int] | None] = field(default_factory=list)  # None: compressed, not decoded
    encoding: str = ""
    unreadable: int = 0
    last_error: str = ""

    def stamps(self) -> np.ndarray:
        """Header stamps; the record times instead where a driver leaves every stamp at zero."""
        stamps = np.asarray(self.stamps_s)
        return stamps if stamps.any() else np.asarray(self.received_s)


def scan_bag(bag: str | Path, options: ImportOptions | None = None, progress: bool = True) -> BagScan:
    """Read one bag's topics, check them and plan its frames; raise UserError describing the bag if it gives none."""
    options = options or ImportOptions()
    path = Path(bag)
    with _opened(path) as reader:
        found = {topic: (info.msgtype, info.msgcount) for topic, info in reader.topics.items()}
        role_of = _check_topics(path, options.topics, found)
        connections = [c for c in reader.connections if c.topic in role_of]
        images = {"color": _SeenImages(), "depth": _SeenImages()}
        history = CommandHistory(options.max_command_age_s)
        intrinsics, unreadable_other = None, 0
        ordinal = -1
        total = sum(found[topic][1] for topic in role_of)
        bar = tqdm(
            total=total, unit=" messages", desc=f"checking {path.name}", disable=None if progress else True, leave=False
        )
        try:
            for ordinal, (connection, time_ns, raw) in enumerate(reader.messages(connections=connections)):
                bar.update()
                role = role_of[connection.topic]
                try:
                    msg = reader.deserialize(raw, connection.msgtype)
                except Exception:  # a damaged message of any kind: count it, keep going
                    if role in images:
                        images[role].unreadable += 1
                        images[role].last_error = "it does not deserialize"
                    else:
                        unreadable_other += 1
                    continue
                if role == "command":
                    history.add(twist_to_command(msg, time_ns * 1e-9))
                elif role == "camera_info":
                    intrinsics = intrinsics or camera_info_to_intrinsics(msg)
                else:
                    _scan_image(images[role], role, msg, ordinal, time_ns * 1e-9)
        except UserError:
            raise
        except Exception as err:
            raise UserError(
                f"{path} is truncated or damaged: reading stopped after {ordinal + 1} messages "
                f"({type(err).__name__}: {err})"
            ) from None
        finally:
            bar.close()
        duration_s = reader.duration * 1e-9
    return _plan(path, options, role_of, images, history, intrinsics, unreadable_other, duration_s)


def _scan_image(seen: _SeenImages, role: str, msg, ordinal: int, received_s: float) -> None:
    compressed = is_compressed(msg)
    try:
        # Raw images decode fast enough to check them all; compressed ones only the first.
        shape = _decode(role, msg).shape[:2] if not compressed or not seen.ordinals else None
    except ImageError as err:
        seen.unreadable += 1
        seen.last_error = str(err)
        return
    seen.encoding = seen.encoding or (msg.format if compressed else msg.encoding)
    seen.ordinals.append(ordinal)
    seen.stamps_s.append(_stamp_s(msg))
    seen.received_s.append(received_s)
    seen.shapes.append(shape)


def _plan(
    path: Path,
    options: ImportOptions,
    topic_roles: dict[str, str],
    images: dict[str, _SeenImages],
    history: CommandHistory,
    intrinsics: CameraIntrinsics | None,
    unreadable_other: int,
    duration_s: float,
) -> BagScan:
    topics = options.topics
    for role, seen in images.items():
        if not seen.ordinals:
            raise UserError(
                f"{path}: none of the {seen.unreadable} images on {getattr(topics, role)} "
                f"could be read ({seen.last_error})"
            )
    if len(history) == 0:
        raise UserError(f"{path}: none of the messages on the command topic {topics.command} could be read")
    color, depth = images["color"], images["depth"]
    counts = FrameCounts(
        color=len(color.ordinals),
        depth=len(depth.ordinals),
        commands=len(history),
        unreadable=color.unreadable + depth.unreadable + unreadable_other,
    )
    pairs = match_color_depth(color.stamps(), depth.stamps(), options.slop_s)
    counts.pairs = len(pairs)
    if not pairs:
        offset = nearest_offset_s(color.stamps(), depth.stamps())
        raise UserError(
            f"{path}: no color image on {topics.color} has a depth image on {topics.depth} "
            f"within --slop {options.slop_s:g} s (typically {offset * 1000:.0f} ms apart); "
            "raise --slop or check the topics"
        )
    depth_shape = depth.shapes[pairs[0][1]]
    color_hw = next((color.shapes[ci] for ci, _ in pairs if color.shapes[ci] is not None), depth_shape)
    if color_hw != depth_shape:
        raise UserError(
            f"{path}: depth images are {depth_shape[1]}x{depth_shape[0]} but color images are "
            f"{color_hw[1]}x{color_hw[0]}; record depth aligned to color "
            "(realsense-ros align_depth:=true, /camera/aligned_depth_to_color/image_raw)"
        )
    frames = []
    for ci, di in pairs:
        if depth.shapes[di] != depth_shape or color.shapes[ci] not in (None, depth_shape):
            counts.size_mismatch += 1
            continue
        command = history.label_for(max(color.received_s[ci], depth.received_s[di]))
        if command is None:
            counts.stale_command += 1
            continue
        stamp_s = color.stamps_s[ci] or color.received_s[ci]
        frames.append(PlannedFrame(color.ordinals[ci], depth.ordinals[di], stamp_s, command))
    if not frames:
        raise UserError(
            f"{path}: none of the {counts.pairs} color+depth pairs has a command on {topics.command} "
            f"in the {options.max_command_age_s:g} s before it "
            f"({counts.describe(options.max_command_age_s)}); "
            "raise --max-command-age or check --cmd-vel-topic"
        )
    return BagScan(
        path=path,
        options=options,
        topic_roles=topic_roles,
        counts=counts,
        frames=frames,
        color_shape=(*depth_shape, 3),
        depth_shape=depth_shape,
        encodings={"color": color.encoding, "depth": depth.encoding},
        intrinsics=intrinsics,
        duration_s=duration_s,
    )


def write_episode(scan: BagScan, dataset_root: str | Path, name: str, progress: bool = True) -> FrameCounts:
    """Decode the planned frames of a scanned bag and add them to the dataset as episode `name`."""
    root = init_dataset(dataset_root)
    target = root / "episodes" / name
    if target.exists():
        raise DatasetError(f"episode {target} already exists; pass --prefix or choose another --out")
    meta = EpisodeMeta(
        source="bag",
        environment=scan.options.environment or scan.path.stem,
        family=scan.options.family,
        color_shape=scan.color_shape,
        depth_shape=scan.depth_shape,
        depth_scale_m=0.001,
        intrinsics=scan.intrinsics,
        extra={
            "bag": str(scan.path.resolve()),
            "topics": {role: t for t, role in scan.topic_roles.items()},
            "encodings": scan.encodings,
            "max_command_age_s": scan.options.max_command_age_s,
            "slop_s": scan.options.slop_s,
        },
    )
    check_frame_size(root, tuple(meta.color_shape))
    counts = replace(scan.counts)
    staging = root / f".import-{os.getpid()}-{name}"
    try:
        with (
            EpisodeWriter(staging, name, meta) as writer,
            tqdm(total=len(scan.frames), unit=" frames", desc=name, disable=None if progress else True) as bar,
        ):
            for frame, color, depth in _decoded_frames(scan, counts):
                writer.append(
                    color,
                    depth,
                    frame.command.angular_velocity_radps,
                    frame.command.linear_velocity_mps,
                    frame.timestamp_s,
                )
                counts.written += 1
                bar.update()
        os.rename(staging / "episodes" / name, target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return counts


def _decoded_frames(scan: BagScan, counts: FrameCounts):
    """Yield (frame, color RGB, depth mm) in plan order, decoding only the planned messages."""
    role_of_ordinal = {}
    for frame in scan.frames:
        role_of_ordinal[frame.color_ordinal] = "color"
        role_of_ordinal[frame.depth_ordinal] = "depth"
    decoded: dict[int, np.ndarray | None] = {}
    pending = iter(scan.frames)
    frame = next(pending, None)
    with _opened(scan.path) as reader:
        connections = [c for c in reader.connections if c.topic in scan.topic_roles]
        for ordinal, (connection, _, raw) in enumerate(reader.messages(connections=connections)):
            role = role_of_ordinal.get(ordinal)
            if role is None:
                continue
            try:
                decoded[ordinal] = _decode(role, reader.deserialize(raw, connection.msgtype))
            except Exception:  # checked by the scan, so only a compressed image can fail here
                decoded[ordinal] = None
            while frame is not None and frame.color_ordinal in decoded and frame.depth_ordinal in decoded:
                color, depth = decoded.pop(frame.color_ordinal), decoded.pop(frame.depth_ordinal)
                if color is None or depth is None:
                    counts.unreadable += 1
                elif color.shape != scan.color_shape:
                    counts.size_mismatch += 1
                else:
                    yield frame, color, depth
                frame = next(pending, None)


def import_bags(
    bags: list[str | Path],
    dataset_root: str | Path,
    options: ImportOptions | None = None,
    prefix: str = "",
    progress: bool = True,
    on_scanned=None,
) -> list[tuple[BagScan, str, FrameCounts]]:
    """Scan every bag, then write one episode per bag; returns (scan, episode name, counts) per bag.

    Nothing is written unless every bag scans cleanly and no episode name is taken.
    `on_scanned(scan)` is called after each scan (the CLI prints it).
    """
    options = options or ImportOptions()
    root = Path(dataset_root)
    if root.exists():
        init_dataset(root)  # refuse a directory that is not a fusionnav dataset before the long scans
    names = [episode_name_for(bag, prefix) for bag in bags]
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise UserError(
            f"several bags would become the same episode {', '.join(twice)}; import them separately with --prefix"
        )
    scans = []
    for bag in bags:
        scans.append(scan_bag(bag, options, progress))
        if on_scanned:
            on_scanned(scans[-1])
    root = init_dataset(root)
    taken = [n for n in names if (root / "episodes" / n).exists()]
    if taken:
        raise DatasetError(
            f"{root} already holds episode {', '.join(taken)} (imported before?); "
            "pass --prefix to import again under new names"
        )
    return [(scan, name, write_episode(scan, root, name, progress)) for scan, name in zip(scans, names, strict=True)]
