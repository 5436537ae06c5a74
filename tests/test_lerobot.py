"""LeRobot datasets both ways: the export follows LeRobot's format v3.0 and re-imports to the same episodes."""

import io
import json
import shutil

import numpy as np
import pytest

pa = pytest.importorskip("pyarrow", reason="the lerobot extra (pyarrow) is not installed")
av = pytest.importorskip("av", reason="the lerobot extra (PyAV) is not installed")
import pyarrow.parquet as pq  # noqa: E402
from PIL import Image  # noqa: E402

from fusionnav.cli import main  # noqa: E402
from fusionnav.data.episodes import DatasetError, list_episodes  # noqa: E402
from fusionnav.data.lerobot import export_lerobot, import_lerobot  # noqa: E402
from fusionnav.data.synthetic import write_synthetic_dataset  # noqa: E402

FPS = 5  # the synthetic episodes' frame rate
COLOR_MEAN_ABS_ERROR_BOUND = 8  # of 255: AV1 at CRF 30 (LeRobot's default) on the noisy 45x80 toy frames gives ~3.5
# the keys LeRobot 0.4's create_empty_dataset_info writes into meta/info.json
INFO_KEYS = {
    "codebase_version",
    "robot_type",
    "total_episodes",
    "total_frames",
    "total_tasks",
    "chunks_size",
    "data_files_size_in_mb",
    "video_files_size_in_mb",
    "fps",
    "splits",
    "data_path",
    "video_path",
    "features",
}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("lerobot")
    data = write_synthetic_dataset(root / "data", episodes=3, frames_per_episode=12, view_rays=True)
    export_lerobot(data, root / "lerobot", progress=False)
    return data, root / "lerobot"


def info_of(lerobot_dir) -> dict:
    return json.loads((lerobot_dir / "meta" / "info.json").read_text())


def test_reimport_gives_back_labels_and_depth_exactly_and_color_within_the_codec_error(exported, tmp_path):
    data, lerobot_dir = exported
    import_lerobot(lerobot_dir, tmp_path / "back", progress=False)
    originals, returned = list_episodes(data), list_episodes(tmp_path / "back")
    assert [e.name for e in returned] == [e.name for e in originals]
    for original, back in zip(originals, returned, strict=True):
        assert back.meta == original.meta
        np.testing.assert_array_equal(back.timestamps_s, original.timestamps_s)
        np.testing.assert_array_equal(back.angular_velocity_radps, original.angular_velocity_radps)
        np.testing.assert_array_equal(back.linear_velocity_mps, original.linear_velocity_mps)
        np.testing.assert_array_equal(back.depth, original.depth)
        np.testing.assert_array_equal(back.view_rays_m, original.view_rays_m)
        error = np.abs(back.color.astype(np.int16) - original.color.astype(np.int16)).mean()
        assert error < COLOR_MEAN_ABS_ERROR_BOUND, f"{original.name}: color mean abs error {error:.2f} of 255"


def test_info_json_has_lerobot_v3_keys_features_and_the_camera(exported):
    data, lerobot_dir = exported
    info = info_of(lerobot_dir)
    assert INFO_KEYS <= set(info)
    assert info["codebase_version"] == "v3.0"
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"], info["fps"]) == (3, 36, 1, FPS)
    assert info["splits"] == {"train": "0:3"}
    features = info["features"]
    assert features["observation.images.color"]["dtype"] == "video"
    assert features["observation.images.color"]["shape"] == [45, 80, 3]
    assert features["observation.images.color"]["info"]["video.codec"] == "av1"
    assert features["observation.images.depth"] == {
        "dtype": "image",
        "shape": [45, 80, 1],
        "names": ["height", "width", "channels"],
    }
    assert features["action"] == {
        "dtype": "float32",
        "shape": [2],
        "names": ["angular_velocity_radps", "linear_velocity_mps"],
    }
    for key in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert key in features
    intrinsics = list_episodes(data)[0].meta.intrinsics
    assert info["fusionnav"]["depth_scale_m"] == 0.001
    assert info["fusionnav"]["intrinsics"]["fx"] == intrinsics.fx


def test_frame_table_columns_and_indices_agree_with_fps_and_the_episode_table(exported):
    _, lerobot_dir = exported
    info = info_of(lerobot_dir)
    frames = pq.read_table(lerobot_dir / "data/chunk-000/file-000.parquet")
    stored = {k for k, f in info["features"].items() if f["dtype"] != "video"}
    assert set(frames.column_names) == stored
    assert frames.schema.field("action").type == pa.list_(pa.float32(), 2)
    assert frames.schema.field("timestamp").type == pa.float32()
    assert frames.schema.field("observation.images.depth").type == pa.struct(
        [("bytes", pa.binary()), ("path", pa.string())]
    )
    episodes = pq.read_table(lerobot_dir / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [e["episode_index"] for e in episodes] == [0, 1, 2]
    np.testing.assert_array_equal(frames.column("index").to_numpy(), np.arange(36))
    video_start = 0.0
    for episode in episodes:
        start, stop = episode["dataset_from_index"], episode["dataset_to_index"]
        assert stop - start == episode["length"] == 12
        assert episode["tasks"] == ["drive forward and avoid the obstacles"]
        rows = frames.slice(start, stop - start)
        assert set(rows.column("episode_index").to_pylist()) == {episode["episode_index"]}
        np.testing.assert_array_equal(rows.column("frame_index").to_numpy(), np.arange(12))
        np.testing.assert_allclose(rows.column("timestamp").to_numpy(), np.arange(12) / FPS, atol=1e-6)
        assert episode["videos/observation.images.color/from_timestamp"] == pytest.approx(video_start)
        video_start = episode["videos/observation.images.color/to_timestamp"]
        assert video_start - episode["videos/observation.images.color/from_timestamp"] == pytest.approx(12 / FPS)
    tasks = pq.read_table(lerobot_dir / "meta/tasks.parquet")
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["__index_level_0__"]
    assert tasks.to_pylist() == [{"task_index": 0, "__index_level_0__": "drive forward and avoid the obstacles"}]


def test_depth_cells_are_lossless_16_bit_pngs(exported):
    data, lerobot_dir = exported
    frames = pq.read_table(lerobot_dir / "data/chunk-000/file-000.parquet")
    cell = frames.column("observation.images.depth")[0].as_py()
    image = Image.open(io.BytesIO(cell["bytes"]))
    assert (image.format, image.mode) == ("PNG", "I;16")
    np.testing.assert_array_equal(np.asarray(image), list_episodes(data)[0].depth[0])


def test_the_video_holds_every_frame_at_fps(exported):
    _, lerobot_dir = exported
    with av.open(str(lerobot_dir / "videos/observation.images.color/chunk-000/file-000.mp4")) as container:
        stream = container.streams.video[0]
        times = [float(frame.time) for frame in container.decode(stream)]
        assert (stream.codec.canonical_name, stream.pix_fmt, stream.width, stream.height) == ("av1", "yuv420p", 80, 45)
    np.testing.assert_allclose(times, np.arange(36) / FPS, atol=1e-4)  # LeRobot's default tolerance_s


def test_stats_json_covers_every_feature_with_lerobot_statistics(exported):
    _, lerobot_dir = exported
    stats = json.loads((lerobot_dir / "meta" / "stats.json").read_text())
    assert set(stats) == set(info_of(lerobot_dir)["features"])
    for feature in stats.values():
        assert set(feature) == {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}
    assert np.asarray(stats["observation.images.color"]["mean"]).shape == (3, 1, 1)
    assert (
        0 <= np.min(stats["observation.images.color"]["min"]) <= np.max(stats["observation.images.color"]["max"]) <= 1
    )
    assert stats["observation.images.depth"]["max"] == [[[4000.0]]]  # depth units, as LeRobot's loader returns them


def lerobot_copy(lerobot_dir, tmp_path, edit_info=None):
    copy = tmp_path / "copy"
    shutil.copytree(lerobot_dir, copy)
    if edit_info:
        info = info_of(copy)
        edit_info(info)
        (copy / "meta" / "info.json").write_text(json.dumps(info))
    return copy


def test_import_refuses_a_v2_dataset_and_says_to_convert_it(exported, tmp_path):
    copy = lerobot_copy(exported[1], tmp_path, lambda info: info.update(codebase_version="v2.1"))
    with pytest.raises(DatasetError, match="codebase_version v2.1; convert it"):
        import_lerobot(copy, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()


def test_import_refuses_a_dataset_without_depth(exported, tmp_path):
    copy = lerobot_copy(exported[1], tmp_path, lambda info: info["features"].pop("observation.images.depth"))
    with pytest.raises(DatasetError, match="no feature 'observation.images.depth'"):
        import_lerobot(copy, tmp_path / "out", progress=False)


def test_import_of_taken_names_changes_nothing(exported, tmp_path):
    data, lerobot_dir = exported
    target = tmp_path / "data"
    shutil.copytree(data, target)
    before = sorted(p.name for p in (target / "episodes").iterdir())
    with pytest.raises(DatasetError, match="already holds episode toy-000"):
        import_lerobot(lerobot_dir, target, progress=False)
    import_lerobot(lerobot_dir, target, prefix="again-", progress=False)
    after = sorted(p.name for p in (target / "episodes").iterdir())
    assert after == sorted(before + [f"again-{name}" for name in before])
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())


def test_cli_errors_are_one_line_with_exit_2(exported, tmp_path, capsys):
    data, lerobot_dir = exported
    (tmp_path / "broken" / "meta").mkdir(parents=True)
    (tmp_path / "broken" / "meta" / "info.json").write_text("{not json")
    assert main(["import-lerobot", str(tmp_path / "broken"), "--out", str(tmp_path / "x")]) == 2
    assert main(["import-lerobot", str(tmp_path / "missing"), "--out", str(tmp_path / "x")]) == 2
    assert main(["data", "export-lerobot", str(data), "--out", str(lerobot_dir)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 3 and all(line.startswith("fusionnav: error: ") for line in lines)
    assert "unreadable" in lines[0] and "no meta/info.json" in lines[1] and "not empty" in lines[2]
