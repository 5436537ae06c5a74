"""`fusionnav sim dagger`: the policy drives, the demonstrator labels the states it reaches."""

import json

import numpy as np
import pytest

from fusionnav.cli import main
from fusionnav.data.episodes import Episode, list_episodes
from fusionnav.errors import UserError
from fusionnav.sim.camera import CameraParams
from fusionnav.sim.dagger import aggregate
from fusionnav.sim.demonstrator import DemonstratorParams

SHORT = {"length_m": "4.5"}
TINY_CAMERA = CameraParams(width=48, height=27)
RATES = set(np.round(DemonstratorParams().turn_rates_radps, 6))


def always_left(color, depth, depth_scale_m=0.001):  # a 0.5 m circle: into the left wall
    return 0.2


def test_a_bad_policy_crashes_and_every_state_it_reached_is_labelled_by_the_demonstrator(tmp_path):
    [episode] = aggregate(
        always_left,
        tmp_path / "d",
        "known",
        1,
        seed_start=500_010,
        beta=0.0,
        world=SHORT,
        camera=TINY_CAMERA,
        progress=False,
    )
    assert episode.outcome == "collision" and episode.frames > 0 and episode.policy_steps == episode.frames
    recorded = Episode(tmp_path / "d" / "episodes" / "dagger-known-s500010")
    labels = np.round(recorded.angular_velocity_radps, 6)
    assert len(recorded) == episode.frames and set(labels) <= RATES
    assert (labels < 0.2).any()  # the demonstrator disagrees: it would steer back to the route
    meta = json.loads((tmp_path / "d" / "episodes" / "dagger-known-s500010" / "meta.json").read_text())
    assert meta["source"] == "sim-dagger" and meta["extra"]["outcome"] == "collision"
    assert meta["extra"]["world_seed"] == 500_010 and meta["extra"]["settings"]["beta"] == 0.0


def test_with_beta_1_the_demonstrator_drives_its_own_labels_to_the_goal(tmp_path):
    [episode] = aggregate(
        always_left,
        tmp_path / "d",
        "known",
        1,
        seed_start=500_010,
        beta=1.0,
        world=SHORT,
        camera=TINY_CAMERA,
        progress=False,
    )
    assert episode.outcome == "goal" and episode.policy_steps == 0
    labels = Episode(tmp_path / "d" / "episodes" / "dagger-known-s500010").angular_velocity_radps
    assert episode.mean_disagreement_radps == pytest.approx(np.mean(np.abs(0.2 - labels)), abs=1e-6)


def test_the_labelling_demonstrator_keeps_the_settings_it_is_given_without_noise(tmp_path):
    kwargs = dict(world=SHORT, camera=TINY_CAMERA, progress=False, beta=1.0)
    aggregate(
        always_left,
        tmp_path / "d",
        "known",
        1,
        seed_start=500_010,
        expert=DemonstratorParams(obstacle_shadow_m=0.7, obstacle_berth_m=0.1, noise_probability=0.04),
        **kwargs,
    )
    meta = json.loads((tmp_path / "d" / "episodes" / "dagger-known-s500010" / "meta.json").read_text())
    assert meta["extra"]["settings"]["demonstrator"]["obstacle_shadow_m"] == 0.7
    assert meta["extra"]["settings"]["demonstrator"]["obstacle_berth_m"] == 0.1
    assert meta["extra"]["settings"]["demonstrator"]["noise_probability"] == 0.0  # labels are noise-free
    assert meta["extra"]["outcome"] == "goal"


def test_rerunning_keeps_finished_episodes_and_a_new_policy_needs_new_seeds(tmp_path):
    kwargs = dict(world=SHORT, camera=TINY_CAMERA, progress=False)
    aggregate(always_left, tmp_path / "d", "known", 1, seed_start=500_010, beta=0.0, **kwargs)
    [again] = aggregate(always_left, tmp_path / "d", "known", 1, seed_start=500_010, beta=0.0, **kwargs)
    assert again.outcome == "kept"
    with pytest.raises(UserError, match="another --seed-start"):
        aggregate(always_left, tmp_path / "d", "known", 1, seed_start=500_010, beta=0.5, **kwargs)
    with pytest.raises(UserError, match="below 1,000,000"):
        aggregate(always_left, tmp_path / "d", "known", 2, seed_start=999_999, **kwargs)


def test_sim_dagger_adds_trainable_episodes_with_a_trained_net(tiny_run, tmp_path, capsys):
    run = tiny_run
    data = tmp_path / "aggregated"
    assert (
        main(
            [
                "sim",
                "dagger",
                str(run),
                "--family",
                "known",
                "--episodes",
                "1",
                "--out",
                str(data),
                "--camera-hw",
                "27",
                "48",
                "--world-param",
                "length_m=4.5",
                "--no-progress",
            ]
        )
        == 0
    )
    assert "1 new episodes" in capsys.readouterr().out
    [episode] = list_episodes(data)
    assert episode.name == "dagger-known-s500000" and len(episode) > 0
    assert main(["sim", "dagger", str(tmp_path / "missing"), "--episodes", "1", "--out", str(data)]) == 2


def test_sim_dagger_labels_with_the_demonstrator_its_data_set_was_recorded_with(tiny_run, tmp_path, capsys):
    data = tmp_path / "data"
    tiny = ["--camera-hw", "27", "48", "--world-param", "length_m=4.5", "--no-progress"]
    record = ["sim", "record", "--episodes", "1", "--out", str(data), "--obstacle-berth-m", "0.1", "--walkers", "seen"]
    record += tiny
    assert main(record) == 0
    dagger = ["sim", "dagger", str(tiny_run), "--episodes", "1", "--out", str(data), *tiny]
    assert main(dagger) == 0
    assert f"labelled by the demonstrator recorded in {data}" in capsys.readouterr().out
    meta = json.loads((data / "episodes" / "dagger-known-s500000" / "meta.json").read_text())
    labeller = meta["extra"]["settings"]["demonstrator"]
    assert labeller["obstacle_berth_m"] == 0.1 and labeller["noise_probability"] == 0.0
    assert labeller["walkers"] == "seen"
    # a flag overrides what was recorded (new worlds: another policy setting needs new seeds)
    assert main([*dagger, "--seed-start", "500001", "--obstacle-berth-m", "0.2", "--person-berth-m", "0.15"]) == 0
    assert "with obstacle_berth_m 0.2, person_berth_m 0.15" in capsys.readouterr().out
    meta = json.loads((data / "episodes" / "dagger-known-s500001" / "meta.json").read_text())
    labeller = meta["extra"]["settings"]["demonstrator"]
    assert labeller["obstacle_berth_m"] == 0.2 and labeller["person_berth_m"] == 0.15 and labeller["walkers"] == "seen"


def test_a_demonstrator_that_sees_walkers_labels_dagger_states_from_where_they_are(tmp_path, monkeypatch):
    from fusionnav.sim.demonstrator import Demonstrator

    observed = []
    observe = Demonstrator.observe
    monkeypatch.setattr(Demonstrator, "observe", lambda self, pose, t: observed.append(t) or observe(self, pose, t))
    kwargs = dict(world={"length_m": "5,6", "turns": "0,0"}, camera=TINY_CAMERA, progress=False, beta=0.0)
    expert = DemonstratorParams(walkers="seen")
    [episode] = aggregate(always_left, tmp_path / "d", "known", 1, seed_start=500_009, expert=expert, **kwargs)
    assert len(observed) >= episode.policy_steps > 0  # each label came after the walkers were looked at again
