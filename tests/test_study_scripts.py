"""The view oracle's camera view (scripts/view_oracle.py) sees what one frame shows; every study script's
--help is checked with the benchmarks' (test_benchmarks.py)."""

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from fusionnav.sim.demonstrator import Demonstrator, DemonstratorParams
from fusionnav.sim.robot import RobotParams
from fusionnav.sim.world import Walker
from fusionnav.sim.world_params import world_params
from fusionnav.sim.worlds import generate_world

SCRIPTS = Path(__file__).resolve().parent.parent / "scripts"


def test_the_camera_view_meets_a_person_where_they_are_not_their_whole_strip():
    spec = importlib.util.spec_from_file_location("view_oracle", SCRIPTS / "view_oracle.py")
    oracle = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(oracle)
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
