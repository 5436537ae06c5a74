"""`record_dataset`: episodes in the core format, metadata, resuming, parallel workers, seed ranges."""

import json

import numpy as np
import pytest

from fusionnav.data.episodes import Episode, list_episodes
from fusionnav.errors import UserError
from fusionnav.sim.camera import CameraParams
from fusionnav.sim.demonstrator import DemonstratorParams
from fusionnav.sim.record import record_dataset
from fusionnav.sim.seeds import TRIAL_SEED_START

SHORT = {"length_m": "4.5"}
TINY_CAMERA = CameraParams(width=48, height=27)
RATES = set(DemonstratorParams().turn_rates_radps)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    root = tmp_path_factory.mktemp("sim") / "data"
    summary = record_dataset(root, "known", episodes=2, seed_start=10, world=SHORT, camera=TINY_CAMERA, progress=False)
    return root, summary


def test_episodes_are_in_the_core_format_at_5_hz_and_0_1_mps(recorded):
    root, summary = recorded
    episodes = list_episodes(root)
    assert [e.name for e in episodes] == ["known-s000010", "known-s000011"]
    for episode in episodes:
        assert episode.color.shape[1:] == (27, 48, 3) and episode.depth.shape[1:] == (27, 48)
        assert np.allclose(np.diff(episode.timestamps_s), 0.2)
        assert np.allclose(episode.linear_velocity_mps, 0.1)
        assert set(np.round(episode.angular_velocity_radps, 6)) <= RATES
        assert episode.color[-1].std() > 0 and (episode.depth[-1] > 0).mean() > 0.5
        assert episode.meta.depth_scale_m == 0.001 and episode.meta.intrinsics.width == 48
    assert summary.frames == sum(len(e) for e in episodes)


def test_metadata_names_the_world_seed_family_and_parameters(recorded):
    root, _ = recorded
    meta = Episode(root / "episodes" / "known-s000011").meta
    assert meta.source == "sim" and meta.family == "known" and meta.environment == "known-s000011"
    extra = meta.extra
    assert extra["world_seed"] == 11 and extra["family"] == "known"
    assert extra["world_params"]["length_m"] == [4.5, 4.5]
    assert extra["outcome"] == "goal" and extra["frames"] == len(Episode(root / "episodes" / "known-s000011"))
    assert extra["settings"]["demonstrator"]["noise_probability"] > 0


def test_rerunning_keeps_finished_episodes_and_rerecords_a_cut_short_one(recorded, tmp_path):
    root, first = recorded
    import shutil

    copy = tmp_path / "data"
    shutil.copytree(root, copy)
    frames_csv = copy / "episodes" / "known-s000011" / "frames.csv"
    rows = frames_csv.read_text().splitlines()
    frames_csv.write_text("\n".join(rows[:20]) + "\n")  # as if killed after 19 frames
    kept_before = (copy / "episodes" / "known-s000010" / "color.u8").stat().st_mtime_ns
    summary = record_dataset(copy, "known", episodes=3, seed_start=10, world=SHORT, camera=TINY_CAMERA, progress=False)
    assert [e["outcome"] for e in summary.episodes][0] == "kept"
    assert (copy / "episodes" / "known-s000010" / "color.u8").stat().st_mtime_ns == kept_before
    again, original = Episode(copy / "episodes" / "known-s000011"), Episode(root / "episodes" / "known-s000011")
    assert len(again) == len(original)
    assert np.array_equal(again.angular_velocity_radps, original.angular_velocity_radps)
    assert np.array_equal(np.asarray(again.depth), np.asarray(original.depth))  # seeded: the same episode again
    assert len(list_episodes(copy)) == 3


def test_adding_episodes_with_other_settings_is_refused(recorded):
    root, _ = recorded
    with pytest.raises(UserError, match="other settings"):
        record_dataset(
            root, "known", episodes=1, seed_start=10, world={"length_m": "5"}, camera=TINY_CAMERA, progress=False
        )


def test_two_workers_record_the_same_episodes_as_one(recorded, tmp_path):
    root, _ = recorded
    record_dataset(
        tmp_path / "parallel",
        "known",
        episodes=2,
        seed_start=10,
        workers=2,
        world=SHORT,
        camera=TINY_CAMERA,
        progress=False,
    )
    for name in ("known-s000010", "known-s000011"):
        one, two = Episode(root / "episodes" / name), Episode(tmp_path / "parallel" / "episodes" / name)
        assert np.array_equal(one.angular_velocity_radps, two.angular_velocity_radps)
        assert np.array_equal(np.asarray(one.color), np.asarray(two.color))


def test_a_worker_records_seeds_until_none_are_left_and_reports_its_error(recorded, tmp_path):
    import multiprocessing

    from fusionnav.sim.record import RecordSettings, _worker
    from fusionnav.sim.world_params import world_params

    root, _ = recorded
    context = multiprocessing.get_context("spawn")
    settings = RecordSettings("known", world_params("known", SHORT), TINY_CAMERA)
    next_index, results = context.Value("i", 0), context.Queue()
    _worker(root, [10, 11], settings, next_index, results)  # both already complete: kept
    reports = [results.get(timeout=5) for _ in range(3)]
    assert [(kind, value["outcome"] if value else None) for kind, value in reports] == [
        ("episode", "kept"),
        ("episode", "kept"),
        ("done", None),
    ]
    assert next_index.value == 2

    other = RecordSettings("known", world_params("known", {"length_m": "5"}), TINY_CAMERA)
    _worker(root, [10], other, context.Value("i", 0), results)  # seed 10 exists with other settings
    (kind, error), (last, _) = results.get(timeout=5), results.get(timeout=5)
    assert kind == "error" and isinstance(error, UserError) and "other settings" in str(error) and last == "done"


def test_a_parallel_run_stops_with_the_error_of_whichever_process_met_it(tmp_path):
    record_dataset(tmp_path / "d", "known", episodes=1, seed_start=11, world=SHORT, camera=TINY_CAMERA, progress=False)
    with pytest.raises(UserError, match="other settings"):  # seed 11 exists with other settings
        record_dataset(
            tmp_path / "d",
            "known",
            episodes=3,
            seed_start=10,
            workers=2,
            world={"length_m": "5"},
            camera=TINY_CAMERA,
            progress=False,
        )


def test_recording_seeds_stay_below_the_trial_seeds(tmp_path):
    with pytest.raises(UserError, match="below 1,000,000"):
        record_dataset(tmp_path / "d", "known", episodes=2, seed_start=TRIAL_SEED_START - 1, progress=False)
    with pytest.raises(UserError, match="family 'attic'"):
        record_dataset(tmp_path / "d", "attic", episodes=1, progress=False)
    assert not (tmp_path / "d").exists()


def test_an_unknown_family_dataset_records_lab_lanes(tmp_path):
    summary = record_dataset(
        tmp_path / "lab",
        "unknown",
        episodes=1,
        seed_start=3,
        world={"length_m": "5"},
        camera=TINY_CAMERA,
        progress=False,
    )
    meta = json.loads((tmp_path / "lab" / "episodes" / "unknown-s000003" / "meta.json").read_text())
    assert meta["family"] == "unknown" and meta["extra"]["world"]["family"] == "unknown"
    assert summary.outcomes == {"goal": 1}
