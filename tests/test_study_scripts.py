"""The view oracle's camera view (scripts/view_oracle.py) sees what one frame shows; lever studies side by
side keep each other's results (scripts/drive_study.py); every study script's --help is checked with the
benchmarks' (test_benchmarks.py)."""

import dataclasses
import importlib.util
import json
import multiprocessing
from pathlib import Path

import numpy as np
import pytest

from fusionnav.sim.demonstrator import Demonstrator, DemonstratorParams
from fusionnav.sim.robot import RobotParams
from fusionnav.sim.world import Walker
from fusionnav.sim.world_params import world_params
from fusionnav.sim.worlds import generate_world

SCRIPTS = Path(__file__).resolve().parent.parent / "scripts"


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _add_arms(results_file: str, prefix: str, count: int) -> None:
    study = _script("drive_study")
    for k in range(count):
        study.add_result(Path(results_file), f"{prefix}{k}", {"cells": {}, "seconds": k})


def test_lever_studies_side_by_side_keep_every_arms_result(tmp_path):
    results = tmp_path / "results.json"
    fork = multiprocessing.get_context("fork")
    studies = [fork.Process(target=_add_arms, args=(str(results), prefix, 40)) for prefix in ("a", "b")]
    for study in studies:
        study.start()
    for study in studies:
        study.join(60)
    assert [study.exitcode for study in studies] == [0, 0]
    assert set(json.loads(results.read_text())) == {f"{prefix}{k}" for prefix in "ab" for k in range(40)}


def test_the_camera_view_meets_a_person_where_they_are_not_their_whole_strip():
    oracle = _script("view_oracle")
    params = world_params(
        "known",
        {"turns": "0", "obstacle_density_per_m": "0", "start_heading_jitter_deg": "0", "start_lateral_jitter_m": "0"},
    )
    empty = generate_world("known", 0, params)
    x, y, _ = empty.start
    across = 0.6 * empty.width_m / 2
    # a person 2 m ahead, walking across from one side (at t = 0) to the other (at t = 5 s)
    walker = Walker((x + 2.0, y + across), (x + 2.0, y - across), 2 * across / 5.0, 0.0, 0.25, 0.0, [])
    world = dataclasses.replace(empty, walkers=[walker], _plans={})
    eye = DemonstratorParams(view_half_angle_deg=34.0, view_rays=35, view_range_m=6.0)
    view = Demonstrator(world, eye, RobotParams())
    ahead = len(oracle.camera_rays(view, world.start, 0.0)) // 2
    at_side, in_front = oracle.camera_rays(view, world.start, 0.0), oracle.camera_rays(view, world.start, 2.5)
    camera_to_person = 2.0 - oracle.CAMERA_FORWARD_M - 0.25
    assert in_front[ahead] == pytest.approx(camera_to_person, abs=0.03)  # mid-crossing: straight ahead
    assert at_side[ahead] > in_front[ahead] + 1.0  # at one side: the middle of the view is free
    assert np.argmin(at_side) != ahead
    disc = view.free_distances(world.start)[1]  # the privileged view meets the whole strip at any time
    assert disc[ahead] < camera_to_person


def test_the_mirror_mean_policy_turns_the_other_way_for_the_mirrored_frame(toy_data, tiny_config, tmp_path):
    """drive_study's cls_mirror_mean: the class probabilities of a frame and its mirror image, averaged side for
    side, make a policy that is exactly mirror-symmetric, whatever the net learnt."""
    pytest.importorskip("torch")
    from fusionnav.train.trainer import train_model

    rates = (-0.4, -0.2, 0.0, 0.2, 0.4)
    run = train_model(tiny_config(toy_data, tmp_path / "run", turn_classes=rates, max_epochs=1))
    policy = _script("drive_study").MirrorMeanPolicy(run)
    rng = np.random.default_rng(0)
    commands = []
    for _ in range(6):
        # columns in pairs, so that resizing to the net's 80 columns commutes with the mirror
        color = rng.integers(0, 256, (90, 80, 3), dtype=np.uint8).repeat(2, axis=1)
        depth = rng.integers(300, 6000, (90, 80), dtype=np.uint16).repeat(2, axis=1)
        direct = policy(color, depth)
        mirrored = policy(color[:, ::-1].copy(), depth[:, ::-1].copy())
        assert min(abs(direct - rate) for rate in rates) < 1e-6  # one of the classes' rates
        assert mirrored == pytest.approx(-direct)
        commands.append(direct)
    assert any(command != 0.0 for command in commands)  # the check above saw turns, not only straight ahead


def test_the_pooled_table_pairs_each_run_with_the_baselines_run_of_the_same_recording_and_seed():
    study = _script("drive_study")

    def entry(*outcomes):  # one cell, trial seed k -> outcomes[k]
        return {"cells": {"known-short": {str(k): ok for k, ok in enumerate(outcomes)}}}

    results = {
        "cls_cjit09": entry(True, True, False, False),
        "cls_cjit09-s1": entry(False, False, False, False),
        "cls_cjit09_rec2": entry(True, True, True, True),
        "cls_x": entry(True, True, True, True),  # 2 worlds more than its partner cls_cjit09
        "cls_x-s1": entry(True, False, False, False),  # 1 more than cls_cjit09-s1
        "cls_x_rec2": entry(False, True, True, True),  # 1 fewer than cls_cjit09_rec2
        "cls_x_rec2-s1": entry(True, True, True, True),  # no partner run: left out
    }
    results["cls_cjit09"]["cells"]["known-full"] = {"0": True}  # a cell its partner did not drive: not counted
    rows = [line for line in study.pooled_table(results, "cls_cjit09") if line.startswith("| cls_x |")]
    assert rows == ["| cls_x | 3 | 4 / 2, 1 / 0, 3 / 4 | 3 / 1 | 0.62 |"]
    assert study.RUN_NAME.match("cls_p20_look03_rec2-s1-w1200000").groupdict() == {
        "lever": "cls_p20_look03",
        "recording": "_rec2",
        "seed": "-s1",
        "worlds": "-w1200000",
    }
