"""Closed-loop trials: the oracle succeeds, a policy that only turns fails, results and plots are written."""

import csv
import functools
import json
import math

import numpy as np
import pytest

import fusionnav.sim.scene as scene
from fusionnav.errors import UserError
from fusionnav.sim.camera import CameraParams, SensorParams
from fusionnav.sim.demonstrator import DemonstratorPolicy
from fusionnav.sim.seeds import TRIAL_SEED_START
from fusionnav.sim.trials import (
    mcnemar_exact_p,
    paired_comparison,
    run_trials,
    run_trials_in_processes,
    wilson_interval,
)

SHORT = {"length_m": "5"}
TINY_CAMERA = CameraParams(width=48, height=27)


def always_left(color, depth, depth_scale_m=0.001):
    return 0.5


@pytest.mark.parametrize("family", ["known", "unknown"])
def test_the_demonstrator_as_oracle_policy_succeeds_in_every_trial(family, tmp_path):
    summary = run_trials(
        DemonstratorPolicy(), family, 3, world=SHORT, camera=TINY_CAMERA, out_dir=tmp_path, progress=False
    )
    assert summary.successes == 3 and summary.success_rate == 1.0
    assert all(r.outcome == "goal" and r.time_s < r.time_limit_s for r in summary.results)


class RenderedDemonstrator(DemonstratorPolicy):
    needs_images = True  # asks for frames it then ignores


@pytest.mark.parametrize("family", ["known", "unknown"])
def test_the_demonstrator_drives_without_rendering_the_same_trials_as_with(family, monkeypatch):
    bare = run_trials(DemonstratorPolicy(), family, 2, world=SHORT, camera=TINY_CAMERA, progress=False)
    rendered = run_trials(RenderedDemonstrator(), family, 2, world=SHORT, camera=TINY_CAMERA, progress=False)
    assert [r.path for r in bare.results] == [r.path for r in rendered.results]
    assert [r.closest_m for r in bare.results] == [r.closest_m for r in rendered.results]

    def no_renderer(*args):
        raise AssertionError("the demonstrator's trials rendered a frame")

    monkeypatch.setattr(scene, "SceneRenderer", no_renderer)
    assert run_trials(DemonstratorPolicy(), family, 1, world=SHORT, camera=TINY_CAMERA, progress=False).successes == 1


@pytest.mark.parametrize("family", ["known", "unknown"])
def test_a_policy_that_always_turns_left_never_succeeds(family):
    summary = run_trials(always_left, family, 2, world=SHORT, camera=TINY_CAMERA, progress=False)
    assert summary.successes == 0
    assert {r.outcome for r in summary.results} <= {"collision", "timeout"}
    for r in summary.results:  # it circles: the path never gets far from the start
        path = np.array(r.path)
        assert np.linalg.norm(path - path[0], axis=1).max() < 0.5


def test_results_hold_success_rate_with_wilson_interval_per_trial_rows_and_path_plots(tmp_path):
    summary = run_trials(
        DemonstratorPolicy(), "known", 2, world=SHORT, camera=TINY_CAMERA, out_dir=tmp_path, progress=False
    )
    saved = json.loads((tmp_path / "trials.json").read_text())
    assert saved["trials"] == 2 and saved["success_rate"] == 1.0
    assert saved["ci95"] == pytest.approx(list(wilson_interval(2, 2)))
    assert [r["seed"] for r in saved["results"]] == [TRIAL_SEED_START, TRIAL_SEED_START + 1]
    first = saved["results"][0]
    assert first["outcome"] == "goal" and len(first["path"]) == round(first["time_s"] * 5) + 1
    with open(tmp_path / "trials.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [int(r["success"]) for r in rows] == [1, 1] and float(rows[0]["path_length_m"]) > 3.5
    assert (tmp_path / "paths.png").stat().st_size > 10_000
    assert set(summary.files) == {"json", "csv", "paths"}


def test_wilson_interval_matches_known_values():
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)


def _hand_wilson(successes, trials, z=1.96):
    """The closed form the code used before scipy's."""
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


@pytest.mark.parametrize(
    "successes, trials", [(0, 1), (1, 1), (0, 10), (3, 10), (10, 10), (0, 100), (37, 100), (100, 100)]
)
def test_wilson_interval_from_scipy_equals_the_closed_form(successes, trials):
    # 1.96 against scipy's exact 97.5% quantile (1.95996...) moves a bound by less than 1e-5.
    assert wilson_interval(successes, trials) == pytest.approx(_hand_wilson(successes, trials), abs=1e-5)


def test_wilson_interval_of_no_trials_is_the_whole_range():
    assert wilson_interval(0, 0) == (0.0, 1.0)


@pytest.mark.parametrize("only_a, only_b", [(0, 1), (1, 0), (3, 7), (10, 18), (5, 5), (0, 20), (32, 31)])
def test_mcnemar_exact_p_from_scipy_equals_the_binomial_sum(only_a, only_b):
    n = only_a + only_b
    by_hand = min(1.0, 2 * sum(math.comb(n, k) for k in range(min(only_a, only_b) + 1)) / 2**n)
    assert mcnemar_exact_p(only_a, only_b) == pytest.approx(by_hand, rel=1e-9)


def test_paired_comparison_counts_discordant_worlds_and_is_one_without_any():
    a = {1: True, 2: True, 3: False, 4: True}
    b = {1: True, 2: False, 3: True, 4: False}
    assert paired_comparison(a, b) == (2, 1, pytest.approx(1.0))
    assert paired_comparison(a, a) == (0, 0, 1.0)


@pytest.mark.parametrize("modality, zeroed", [("color", "depth"), ("depth", "color"), ("fused", None)])
def test_modality_zeroes_the_other_input_at_run_time(modality, zeroed):
    seen = {"color": [], "depth": []}

    def recording_policy(color, depth, depth_scale_m=0.001):
        assert color.shape == (27, 48, 3) and color.dtype == np.uint8
        assert depth.shape == (27, 48) and depth.dtype == np.uint16 and depth_scale_m == 0.001
        seen["color"].append(int(color.max()))
        seen["depth"].append(int(depth.max()))
        return 0.5 if len(seen["color"]) < 30 else math.nan  # then stop steering

    run_trials(recording_policy, "known", 1, modality=modality, world=SHORT, camera=TINY_CAMERA, progress=False)
    for name, maxima in seen.items():
        assert (max(maxima) == 0) is (name == zeroed)


def test_non_finite_commands_are_counted_and_stop_the_base_as_on_the_robot():
    summary = run_trials(
        lambda c, d, depth_scale_m=0.001: float("nan"),
        "known",
        1,
        world={**SHORT, "obstacle_density_per_m": "0", "start_heading_jitter_deg": "0"},
        camera=TINY_CAMERA,
        sensor=SensorParams.ideal(),
        progress=False,
    )
    result = summary.results[0]
    assert result.nonfinite_commands == result.stopped_ticks == len(result.path) - 1
    assert result.faults == {"bad_output": result.stopped_ticks} and result.failure == "nonfinite_command"
    path = np.array(result.path)
    assert np.ptp(path, axis=0).max() == 0  # the watchdog held it at the start


def test_trial_seeds_must_not_overlap_recording_seeds_and_bad_options_are_refused():
    with pytest.raises(UserError, match="1,000,000"):
        run_trials(always_left, "known", 1, seed_start=5)
    with pytest.raises(UserError, match="modality 'infrared'"):
        run_trials(always_left, "known", 1, modality="infrared")
    with pytest.raises(UserError, match="family"):
        run_trials(always_left, "basement", 1)
    with pytest.raises(UserError, match="trials"):
        run_trials(always_left, "known", 0)


@pytest.fixture
def one_torch_thread():
    """Two torch threads on a 2-core machine shared with other work slow small nets down many times over."""
    torch = pytest.importorskip("torch")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_a_short_trained_net_drives_through_the_harness(tmp_path, one_torch_thread):
    trainer = pytest.importorskip("fusionnav.train.trainer", reason="the trainer is not in this checkout")
    from fusionnav.policy import load_policy
    from fusionnav.sim.record import record_dataset

    camera, world = CameraParams(width=80, height=45), {"length_m": "4"}
    record_dataset(tmp_path / "data", "known", episodes=3, world=world, camera=camera, progress=False)
    run = trainer.train_model(
        trainer.TrainConfig(
            model="netemb",
            data_dir=str(tmp_path / "data"),
            out_dir=str(tmp_path / "run"),
            input_hw=(45, 80),
            model_overrides={"trunk_channels": [8, 16, 16, 16], "embed_dim": 32, "head_dims": [32, 16]},
            lr=1e-3,
            batch_size=32,
            max_epochs=1,
            num_workers=0,
            progress=False,
        )
    )
    for modality in ("fused", "depth"):
        policy = load_policy(run, modality=modality)
        summary = run_trials(
            policy,
            "known",
            1,
            modality=modality,
            world=world,
            camera=camera,
            out_dir=tmp_path / modality,
            progress=False,
        )
        result = summary.results[0]
        assert result.outcome in {"goal", "collision", "timeout"} and result.nonfinite_commands == 0
        assert len(result.path) > 5 and result.mean_abs_angular_velocity_radps < 1.0
        assert (tmp_path / modality / "paths.png").is_file()
    one_process = run_trials(load_policy(run), "known", 3, world=world, camera=camera, progress=False)
    two_processes = run_trials_in_processes(
        functools.partial(load_policy, run),
        2,
        "known",
        3,
        world=world,
        camera=camera,
        out_dir=tmp_path / "two",
        progress=False,
    )
    assert [r.seed for r in two_processes.results] == [TRIAL_SEED_START + i for i in range(3)]
    assert [(r.outcome, r.path) for r in two_processes.results] == [(r.outcome, r.path) for r in one_process.results]
    assert two_processes.policy == "netemb" and (tmp_path / "two" / "paths.png").is_file()
