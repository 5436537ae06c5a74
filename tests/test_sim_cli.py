"""The simulator's commands as a user runs them: outputs where asked, one clear line on bad input."""

import argparse
import json
import shutil

import numpy as np
import pytest

from fusionnav.cli import main
from fusionnav.data.episodes import Episode
from fusionnav.sim.cli import reference_demonstrator
from fusionnav.sim.demonstrator import DemonstratorParams
from fusionnav.sim.record import recorded_camera, recorded_demonstrator

SMALL = ["--camera-hw", "27", "48", "--world-param", "length_m=5"]


def test_sim_show_writes_the_map_and_views(tmp_path, capsys):
    out = tmp_path / "world.png"
    assert main(["sim", "show", "--family", "unknown", "--seed", "1000002", "--out", str(out), *SMALL]) == 0
    assert out.stat().st_size > 20_000
    assert "unknown world 1000002" in capsys.readouterr().out


def test_sim_record_keeps_the_demonstrators_obstacle_shadow_and_berth_in_the_metadata(tmp_path):
    data = tmp_path / "data"
    argv = ["sim", "record", "--episodes", "1", "--obstacle-shadow-m", "0.6", "--out", str(data), "--no-progress"]
    assert main([*argv, "--obstacle-berth-m", "0.15", *SMALL]) == 0
    episode = Episode(data / "episodes" / "known-s000000")
    assert episode.meta.extra["settings"]["demonstrator"]["obstacle_shadow_m"] == 0.6
    assert episode.meta.extra["settings"]["demonstrator"]["obstacle_berth_m"] == 0.15
    assert episode.meta.extra["outcome"] == "goal"
    # what a failure video compares a policy trained on this data with: the same route, noise off
    labeller = recorded_demonstrator(data)
    assert (labeller.obstacle_shadow_m, labeller.obstacle_berth_m, labeller.noise_probability) == (0.6, 0.15, 0.0)
    assert labeller.reaction_delay_s == DemonstratorParams.recording().reaction_delay_s
    assert recorded_demonstrator(tmp_path / "no-such-data") is None
    # a DAgger episode, whose name sorts first and whose labeller was set apart, is not read for it
    dagger = data / "episodes" / "dagger-known-s500000"
    dagger.mkdir()
    meta = json.loads((data / "episodes" / "known-s000000" / "meta.json").read_text())
    meta["source"], meta["extra"]["settings"]["demonstrator"]["obstacle_berth_m"] = "sim-dagger", 0.4
    (dagger / "meta.json").write_text(json.dumps(meta))
    assert recorded_demonstrator(data).obstacle_berth_m == 0.15


def test_a_net_is_driven_with_its_datas_camera_and_warned_when_told_otherwise(tmp_path, tiny_run, capsys):
    data = tmp_path / "data"
    argv = ["sim", "record", "--episodes", "1", "--camera-pitch-deg", "25", "--out", str(data), "--no-progress"]
    assert main([*argv, *SMALL]) == 0
    assert Episode(data / "episodes" / "known-s000000").meta.extra["settings"]["camera"]["pitch_down_deg"] == 25
    assert recorded_camera(data).pitch_down_deg == 25
    assert recorded_camera(tmp_path / "no-such-data") is None
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    config = json.loads((run / "config.json").read_text())
    config["data"]["root"] = str(data)
    (run / "config.json").write_text(json.dumps(config))
    capsys.readouterr()

    def navigate(out, *flags):
        return main(
            ["navigate", str(run), "--trials", "1", "--out", str(tmp_path / out), "--no-progress", *SMALL, *flags]
        )

    assert navigate("nav") == 0  # no tilt given: the one its demonstrations were recorded with
    said = capsys.readouterr()
    assert f"camera 0.4 m up, pitched 25° down, as {run}'s demonstrations were recorded" in said.out
    assert "warning" not in said.err
    assert navigate("nav-10", "--camera-pitch-deg", "10") == 0
    warning = capsys.readouterr().err
    assert (
        "trained on frames from a camera 0.4 m up, pitched 25° down; this one is 0.4 m up, pitched 10° down" in warning
    )
    assert navigate("nav-25", "--camera-pitch-deg", "25", "--camera-height-m", "0.4") == 0
    said = capsys.readouterr()
    assert "warning" not in said.err and "demonstrations were recorded" not in said.out  # both given: nothing to say
    assert json.loads((tmp_path / "nav" / "trials.json").read_text())["settings"]["camera"]["pitch_down_deg"] == 25


def test_sim_record_then_navigate_the_demonstrator(tmp_path, capsys):
    data = tmp_path / "data"
    assert main(["sim", "record", "--episodes", "2", "--out", str(data), "--no-progress", *SMALL]) == 0
    assert sorted(p.name for p in (data / "episodes").iterdir()) == ["known-s000000", "known-s000001"]
    assert "recorded 2 known episodes" in capsys.readouterr().out
    out = tmp_path / "nav"
    assert main(["navigate", "--demonstrator", "--trials", "2", "--out", str(out), "--no-progress", *SMALL]) == 0
    printed = capsys.readouterr().out
    assert "2/2 succeeded" in printed and "95% CI" in printed
    assert json.loads((out / "trials.json").read_text())["successes"] == 2
    assert {p.name for p in out.iterdir()} == {"trials.json", "trials.csv", "paths.png"}
    out_two = tmp_path / "nav-two-workers"
    assert (
        main(
            [
                "navigate",
                "--demonstrator",
                "--trials",
                "2",
                "--workers",
                "2",
                "--out",
                str(out_two),
                "--no-progress",
                *SMALL,
            ]
        )
        == 0
    )
    assert "2/2 succeeded" in capsys.readouterr().out
    assert (out_two / "trials.csv").read_text() == (out / "trials.csv").read_text()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["sim", "record", "--episodes", "1", "--out", "{tmp}/d", "--world-param", "width_m=0.3"], "width_m 0.3"),
        (
            ["sim", "record", "--episodes", "1", "--out", "{tmp}/d", "--world-param", "height=3"],
            "unknown world parameter",
        ),
        (["sim", "show", "--out", "{tmp}/w.jpg"], "must name a .png"),
        (["navigate", "{tmp}/no-such-run", "--trials", "1"], "does not exist"),
        (["navigate", "--trials", "1", "--out", "{tmp}/n"], "either a RUN directory or --demonstrator"),
        (["navigate", "--demonstrator", "--trials", "1", "--out", "{tmp}/n", "--seed-start", "3"], "1,000,000"),
        (["navigate", "--demonstrator", "--out", "{tmp}/n", "--workers", "0"], "--workers must be >= 1"),
        (["navigate", "--demonstrator", "--out", "{tmp}/n", "--camera-pitch-deg", "75"], "in [-45, 60], got 75"),
        (["sim", "record", "--episodes", "1", "--out", "{tmp}/d", "--camera-pitch-deg", "nan"], "--camera-pitch-deg"),
        (["sim", "record", "--episodes", "1", "--out", "{tmp}/d", "--camera-height-m", "3"], "--camera-height-m"),
    ],
)
def test_bad_input_gets_one_clear_line_and_exit_code_2(argv, message, tmp_path, capsys):
    assert main([a.replace("{tmp}", str(tmp_path)) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fusionnav: error: ") and message in err and "\n" not in err
    assert not (tmp_path / "d").exists() and not (tmp_path / "n").exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["sim", "record", "--family", "garage", "--episodes", "1", "--out", "{tmp}/d"], "'known', 'unknown'"),
        (["navigate", "--demonstrator", "--out", "{tmp}/n", "--modality", "sonar"], "'fused', 'color', 'depth'"),
    ],
)
def test_a_family_or_modality_outside_the_choices_is_refused_with_the_choices(argv, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([a.replace("{tmp}", str(tmp_path)) for a in argv])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fusionnav: error: ") and "invalid choice" in err and message in err and "\n" not in err
    assert not (tmp_path / "d").exists() and not (tmp_path / "n").exists()


@pytest.mark.parametrize(
    "argv", [["sim", "--help"], ["sim", "record", "--help"], ["sim", "show", "--help"], ["navigate", "--help"]]
)
def test_help_explains_families_seeds_and_gives_an_example(argv, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    assert "office corridors" in text and "1,000,000" in text


@pytest.mark.parametrize("family, seed", [("known", 12), ("unknown", 1000003)])
def test_sim_shows_map_names_every_obstacle_and_fits_its_limits_to_what_is_drawn(family, seed):
    import matplotlib.pyplot as plt

    from fusionnav.sim.plots import draw_world
    from fusionnav.sim.worlds import generate_world

    world = generate_world(family, seed)
    fig, ax = plt.subplots()
    draw_world(ax, world, label_obstacles=True)
    labels = [text.get_text() for text in ax.texts if text.get_text()]  # the start arrow is an empty annotation
    assert sorted(labels) == sorted(o.kind for o in world.obstacles)
    boxes = [*world.walls, *world.backdrop]
    reach = np.array([[abs(b.half_x * np.cos(b.yaw)) + abs(b.half_y * np.sin(b.yaw)) for b in boxes]]).T
    reach = np.hstack([reach, [[abs(b.half_x * np.sin(b.yaw)) + abs(b.half_y * np.cos(b.yaw))] for b in boxes]])
    centres = np.array([(b.cx, b.cy) for b in boxes])
    low, high = (centres - reach).min(axis=0), (centres + reach).max(axis=0)
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    margins = np.array([low[0] - x0, low[1] - y0, x1 - high[0], y1 - high[1]])
    assert np.all((margins > 0) & (margins < 0.3)), margins  # everything in view, no wide empty band
    assert ax.get_aspect() == 1.0
    plt.close(fig)


def test_sim_show_and_data_show_draw_depth_in_one_colormap():
    from fusionnav.data import inspect
    from fusionnav.figures import DEPTH_COLORMAP, depth_colormap
    from fusionnav.sim import failure_videos, plots

    assert depth_colormap().name.startswith(DEPTH_COLORMAP)
    assert inspect.depth_colormap is plots.depth_colormap is failure_videos.depth_colormap is depth_colormap


def test_failure_videos_compare_a_run_with_the_demonstrator_that_labelled_its_data(tmp_path, tiny_run):
    data = tmp_path / "data"
    argv = ["sim", "record", "--episodes", "1", "--obstacle-berth-m", "0.2", "--out", str(data), "--no-progress"]
    assert main([*argv, *SMALL]) == 0
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    config = json.loads((run / "config.json").read_text())
    config["data"]["root"] = str(data)
    (run / "config.json").write_text(json.dumps(config))
    args = argparse.Namespace(demonstrator=False, run=str(run), steering="route")
    assert reference_demonstrator(args).obstacle_berth_m == 0.2
    args.run = str(tiny_run)  # trained on synthetic frames: no demonstrator to read, so the default one
    assert reference_demonstrator(args) is None


def test_navigate_drives_the_demonstrator_with_the_route_settings_given(tmp_path, capsys, monkeypatch):
    import fusionnav.sim.demonstrator as demonstrator

    driven = []
    monkeypatch.setattr(demonstrator.DemonstratorPolicy, "sim_reset", _recording_reset(driven))
    out = tmp_path / "nav"
    flags = ["--walkers", "seen", "--person-berth-m", "0.15", "--approach-m", "0.5"]
    argv = ["navigate", "--demonstrator", "--trials", "1", "--out", str(out), "--no-progress", *flags, *SMALL]
    assert main(argv) == 0
    assert "1/1 succeeded" in capsys.readouterr().out
    [params] = driven
    assert (params.walkers, params.person_berth_m, params.approach_m) == ("seen", 0.15, 0.5)
    assert params.obstacle_berth_m == 0.0  # not given: the default


def _recording_reset(driven: list):
    import fusionnav.sim.demonstrator as demonstrator

    original = demonstrator.DemonstratorPolicy.sim_reset

    def sim_reset(self, world, robot):
        driven.append(self.params)
        original(self, world, robot)

    return sim_reset
