"""`fusionnav reproduce` end to end at the tiny profile: every stage, a complete report that agrees
with the metrics files, resumption, and refusal of a directory made with other settings."""

import json
import re
import shutil
from collections import Counter

import numpy as np
import pytest

from fusionnav.cli import main
from fusionnav.errors import UserError
from fusionnav.reproduce.pipeline import STAGES, Study, _camera, profile_differences
from fusionnav.reproduce.profiles import resolve_profile
from fusionnav.reproduce.report import clearance_markdown
from fusionnav.sim.camera import CameraParams
from fusionnav.train.run_config import RunConfig


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study") / "out"
    assert main(["reproduce", "--profile", "tiny", "--out", str(out), "--no-progress", "--logger", "csv"]) == 0
    return out


def _table(report: str, heading: str) -> list[list[str]]:
    section = report.split(heading, 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| ") and not line.startswith("| Network")]
    return [[cell.strip() for cell in row.strip("|").split("|")] for row in rows]


def test_every_stage_finished_and_the_report_links_existing_figures(study):
    stages = sorted(p.stem for p in (study / "stages").glob("*.json"))
    assert stages == sorted(
        [
            "record",
            "lr_search",
            "train",
            "evaluate",
            "dagger_data",
            "ablate",
            "train_dropout",
            "navigate",
            "navigate_full",
            "navigate_demonstrator",
            "dagger",
            "latency",
            "report",
        ]
    )
    report = (study / "report.md").read_text()
    links = re.findall(r"\]\(([^)]+\.png)\)", report)
    assert "figures/loss_curves.png" in links and "figures/success_rates.png" in links
    assert {f"figures/saliency-{net}/saliency.png" for net in ("netemb", "netconemb", "netgated")} <= set(links)
    assert all((study / link).is_file() for link in links)
    assert "simulation" in report and "paper" in report


def test_dagger_round_1s_net_is_trained_in_the_ablation_stages_pool_on_the_episodes_aggregated_before_it(study):
    def finished_at(path):
        return path.stat().st_mtime_ns

    stages = study / "stages"
    run = study / "dagger" / "netemb-round-1"
    assert (
        finished_at(stages / "dagger_data.json")
        < finished_at(run / "config.json")
        < finished_at(stages / "ablate.json")
    )
    assert RunConfig.read(run).data.root == str(study / "dagger" / "data-round-1")
    summary = json.loads((stages / "dagger_data.json").read_text())["result"]["summary"]
    assert json.loads((stages / "dagger.json").read_text())["result"]["rounds"] == [summary]
    assert summary.startswith("2 new episodes")


def test_the_report_names_the_world_seeds_and_camera_its_demonstrations_were_recorded_with(study):
    report = (study / "report.md").read_text()
    episodes = json.loads((study / "stages" / "record.json").read_text())["result"]["episodes"]
    assert f"{episodes} demonstrations" in report and f"recorded in world seeds 0–{episodes - 1}." in report
    camera = CameraParams()  # the profile's: it sets neither record.camera_height_m nor record.camera_pitch_deg
    assert f"from a camera {camera.height_m:g} m up, tilted {camera.pitch_down_deg:g}° down (trials use" in report


def test_the_report_gives_each_stages_wall_time_from_its_marker_and_their_total(study):
    rows = _table((study / "report.md").read_text(), "## Stage times")[1:]  # after the header
    seconds = {name: float(sec) for name, sec, _ in rows if name != "**total**"}
    for name in ("record", "lr_search", "train", "ablate", "navigate", "dagger", "latency"):
        assert seconds[name] == json.loads((study / "stages" / f"{name}.json").read_text())["seconds"]
    assert rows[-1][0] == "**total**" and float(rows[-1][1].strip("*")) == pytest.approx(sum(seconds.values()), abs=0.1)


def test_the_saliency_lines_agree_with_the_saliency_files(study):
    report = (study / "report.md").read_text()
    for net, name in (("netemb", "NetEmb"), ("netgated", "NetGated")):
        summary = json.loads((study / "figures" / f"saliency-{net}" / "saliency.json").read_text())
        assert f"- {name}: color {summary['mean_color_share']:.0%}" in report
    assert "the gate weighs color" in report.split("- NetGated:", 1)[1].splitlines()[0]


def test_table_2_in_the_report_agrees_with_each_runs_metrics(study):
    rows = _table((study / "report.md").read_text(), "## Table 2")
    assert [r[0] for r in rows] == ["NetEmb", "NetConEmb", "NetGated"]
    for row, net in zip(rows, ["netemb", "netconemb", "netgated"]):
        metrics = json.loads((study / "runs" / net / "metrics.json").read_text())
        assert row[1:5] == [
            f"{1e3 * metrics['mae_radps']:.2f}",
            f"{1e3 * metrics['rmse_radps']:.2f}",
            f"{1e3 * metrics['medae_radps']:.2f}",
            f"{metrics['variance_score']:.2f}",
        ]
        assert row[5] != "–"  # the paper's numbers stand beside ours


def test_table_3_has_both_modalities_of_every_net_from_their_runs(study):
    rows = _table((study / "report.md").read_text(), "## Table 3")
    assert len(rows) == 6
    for row in rows:
        net = row[0].lower()
        modality = "color" if row[1] == "Color Images" else "depth"
        metrics = json.loads((study / "runs" / f"{net}-{modality}" / "metrics.json").read_text())
        assert row[2] == f"{1e3 * metrics['mae_radps']:.2f}"


def test_success_table_has_every_cell_with_counts_from_the_trial_files(study):
    rows = _table((study / "report.md").read_text(), "## Closed-loop trials")
    assert len(rows) == 3 * 3 * 2  # nets x modalities x families
    for row in rows:
        net = {"NetEmb": "netemb", "NetConEmb": "netconemb", "NetGated": "netgated"}[row[0]]
        trials = json.loads((study / "trials" / net / f"{row[2]}-{row[1]}" / "trials.json").read_text())
        assert row[3] == f"{trials['successes']}/{trials['trials']}"
    dropout_rows = _table((study / "report.md").read_text(), "## Beyond the paper")
    assert sum("modality dropout" in r[0] for r in dropout_rows) == 3 * 2  # nets x families, depth only


def test_the_failure_table_counts_each_cells_failures_by_class_from_its_trial_file(study):
    from fusionnav.sim.failures import FAILURE_CLASSES, failure_details

    rows = _table((study / "report.md").read_text(), "## Why closed-loop trials failed")
    assert len(rows) == 3 * 3 * 2 + 3 * 2 + 3 * 2  # nets x inputs x families, dropout nets depth only, full length
    names = {"NetEmb": "netemb", "NetConEmb": "netconemb", "NetGated": "netgated"}
    for row in rows:
        net, dropout = row[0].split(" + ")[0], "+ modality dropout" in row[0]
        run = names[net] + ("-dropout" if dropout else "")
        family, full_length = row[2].split(" ")[0], row[2].endswith("(full length)")
        cell = study / ("trials-full" if full_length else "trials") / run / f"{family}-{row[1]}"
        trials = json.loads((cell / "trials.json").read_text())
        failures = [r["failure"] for r in trials["results"] if not r["success"]]
        assert row[3] == f"{len(failures)}/{trials['trials']}" and None not in failures
        side_on = [r["failure"] for r in trials["results"] if r.get("side_on")]
        kinds = Counter(r["obstacle_kind"] for r in trials["results"] if r["failure"] == "obstacle")
        assert trials["obstacle_kinds"] == dict(kinds.most_common())
        assert row[4:] == [
            str(failures.count(kind)) + failure_details(side_on.count(kind), kinds if kind == "obstacle" else None)
            for kind in FAILURE_CLASSES
        ]


def test_the_dagger_table_agrees_with_its_trial_files_and_compares_on_the_same_worlds(study):
    rows = _table((study / "report.md").read_text(), "## Beyond the paper: DAgger")
    assert [r[0] for r in rows] == ["NetEmb, demonstrations only", "NetEmb, DAgger round 1"]
    trials = [
        json.loads((study / "dagger" / "trials" / run / "trials.json").read_text())
        for run in ("netemb", "netemb-round-1")
    ]
    for row, t in zip(rows, trials):
        assert row[2] == f"{t['successes']}/{t['trials']}"
    assert [r["seed"] for r in trials[0]["results"]] == [r["seed"] for r in trials[1]["results"]]
    base, dagger = ({r["seed"]: r["success"] for r in t["results"]} for t in trials)
    only_dagger = sum(dagger[s] and not base[s] for s in base)
    only_base = sum(base[s] and not dagger[s] for s in base)
    assert row[4] == f"{only_dagger} / {only_base}"
    round_data = study / "dagger" / "data-round-1" / "episodes"
    names = sorted(p.name for p in round_data.iterdir())
    assert sum(n.startswith("dagger-known-s") for n in names) == 2
    assert set(names) - {n for n in names if n.startswith("dagger-")} == {
        p.name for p in (study / "data" / "episodes").iterdir()
    }
    demonstration = next(n for n in names if not n.startswith("dagger-"))
    assert (round_data / demonstration / "color.u8").stat().st_nlink >= 2  # linked, not copied


def test_table_1_marks_the_learning_rate_each_net_was_trained_with(study):
    for net in ("netemb", "netconemb", "netgated"):
        best = json.loads((study / "lr_search" / net / "lr_search.json").read_text())["best_lr"]
        assert json.loads((study / "runs" / net / "config.json").read_text())["training"]["lr"] == best


def test_every_run_and_grid_search_of_the_study_logs_its_epochs_with_the_logger_asked_for(study):
    for net in ("netemb", "netconemb", "netgated"):
        (train_log,) = (study / "runs" / net / "logs" / "train").glob("version_*/metrics.csv")
        header = train_log.read_text().splitlines()[0].split(",")
        assert {"epoch", "train_loss", "val_loss", "lr"} <= set(header)
        assert ("val_gate_depth" in header) is (net == "netgated")
        assert len(list((study / "lr_search" / net / "logs").glob("lr_*/version_*/metrics.csv"))) == 2


def test_rerun_skips_finished_stages(study, capsys):
    # without --logger: how a study runs is no profile setting, so it may change on a rerun
    before = (study / "report.md").stat().st_mtime_ns
    assert main(["reproduce", "--profile", "tiny", "--out", str(study), "--no-progress"]) == 0
    assert capsys.readouterr().out.count("done earlier, skipping") == len(STAGES)
    assert (study / "report.md").stat().st_mtime_ns == before


def test_a_directory_made_with_other_settings_is_refused_naming_the_setting(study, capsys):
    assert main(["reproduce", "--profile", "tiny", "--out", str(study), "--set", "trials.per_cell=3"]) == 2
    assert "different settings (trials.per_cell: 1 -> 3)" in capsys.readouterr().err


def test_a_rerun_may_change_how_fast_the_study_runs(study, capsys):
    faster = ["--set", "trials.workers=1", "--set", "train.parallel=1", "--set", "record.workers=1"]
    assert main(["reproduce", "--profile", "tiny", "--out", str(study), "--no-progress", *faster]) == 0
    assert capsys.readouterr().out.count("done earlier, skipping") == len(STAGES)


def test_a_resumed_study_that_runs_a_stage_writes_its_report_again(study, capsys):
    (study / "stages" / "navigate_demonstrator.json").unlink()  # as in a directory from before that stage existed
    report = study / "report.md"
    report.write_text("stale")
    assert main(["reproduce", "--profile", "tiny", "--out", str(study), "--no-progress"]) == 0
    assert capsys.readouterr().out.count("done earlier, skipping") == len(STAGES) - 2
    assert "## How close the robot came to things" in report.read_text()
    marker = json.loads((study / "stages" / "navigate_demonstrator.json").read_text())
    assert marker["result"]["demonstrator"]["noise_probability"] == 0.0  # which demonstrator drove, noise off


def test_the_clearance_table_says_which_cells_predate_clearances():
    gaps = {"wall": {"median": 0.2, "p10": 0.1, "trials": 2}}
    cell = {"net": "netemb", "family": "known", "worlds": "profile", "modality": "fused", "successes": 2, "trials": 2}
    lines = clearance_markdown(
        [{**cell, "closest_approach_m": gaps}, {**cell, "family": "unknown"}, {**cell, "modality": "depth"}],
        [{**cell, "net": "demonstrator", "closest_approach_m": gaps}],
    )
    text = "\n".join(lines)
    assert "1 of the nets' 2 fused cells were driven before clearances were measured" in text
    assert "it reached the goal in 2/2 known (profile)." in text
    assert [line for line in lines if line.startswith("| NetEmb") or line.startswith("| demonstrator")] == [
        "| NetEmb | known | profile | 0.20 (0.10) |",
        "| demonstrator | known | profile | 0.20 (0.10) |",
    ]
    assert clearance_markdown([cell], []) == []


def test_profile_differences_name_each_setting_but_the_speed_ones():
    stored = {"name": "quick", "record": {"episodes": 20, "workers": 2}, "train": {"parallel": 2, "lr": 1e-3}}
    asked = {"name": "quick", "record": {"episodes": 40, "workers": 1}, "train": {"parallel": 1, "lr": 1e-3}}
    assert profile_differences(stored, asked) == ["record.episodes: 20 -> 40"]
    assert profile_differences([], asked) == ["profile.json: not a settings object"]


def test_a_setting_added_since_a_study_began_differs_only_off_its_default():
    asked = resolve_profile("quick").to_json()
    stored = json.loads(json.dumps(asked))
    del stored["record"]["walkers"], stored["record"]["approach_m"]  # a study from before they existed
    assert profile_differences(stored, asked) == []
    asked_seen = resolve_profile("quick", ["record.walkers=seen"]).to_json()
    assert profile_differences(stored, asked_seen) == ["record.walkers: None -> 'seen'"]


@pytest.mark.parametrize(
    "parallel,runs,processes", [(2, 3, 3), (2, 5, 3), (2, 6, 2), (2, 2, 2), (2, 1, 2), (1, 3, 1), (3, 4, 4)]
)
def test_runs_that_do_not_share_out_evenly_get_one_more_process(parallel, runs, processes, tmp_path):
    study = Study(resolve_profile("quick", [f"train.parallel={parallel}"]), tmp_path)
    assert study.processes(runs) == processes


def test_a_studys_camera_takes_the_tilt_and_height_set_for_it(tmp_path):  # (one camera: recording, trials and DAgger)
    assert _camera(Study(resolve_profile("tiny"), tmp_path)).pitch_down_deg == CameraParams().pitch_down_deg
    assert _camera(Study(resolve_profile("quick"), tmp_path)).pitch_down_deg == 15.0  # the quick profile's own
    tilted = _camera(
        Study(resolve_profile("quick", ["record.camera_pitch_deg=25", "record.camera_height_m=0.3"]), tmp_path)
    )
    assert (tilted.pitch_down_deg, tilted.height_m, tilted.height, tilted.width) == (25.0, 0.3, 90, 160)


def test_profile_overrides_are_typed_and_checked():
    profile = resolve_profile(
        "quick",
        [
            "train.max_epochs=3",
            "trials.families=known",
            "nets.input_hw=36,64",
            'worlds={"known": {"length_m": [4, 5]}}',
        ],
    )
    assert profile.train.max_epochs == 3 and profile.trials.families == ("known",)
    assert profile.nets.input_hw == (36, 64) and profile.worlds == {"known": {"length_m": [4, 5]}}
    with pytest.raises(UserError, match="train has no setting 'epochs'"):
        resolve_profile("quick", ["train.epochs=3"])
    with pytest.raises(UserError, match="unknown profile 'huge'"):
        resolve_profile("huge")


def test_the_clearance_table_gives_each_fused_cell_and_the_demonstrator_in_the_same_worlds(study):
    report = (study / "report.md").read_text()
    rows = _table(report, "## How close the robot came to things")
    families, names = ("known", "unknown"), {"NetEmb": "netemb", "NetConEmb": "netconemb", "NetGated": "netgated"}
    expected = [(n, f, "profile") for n in names for f in families] + [
        (n, f, "full-length") for n in names for f in families
    ]
    expected += [("demonstrator", f, w) for w in ("profile", "full-length") for f in families]
    assert [tuple(r[:3]) for r in rows] == expected
    header = report.split("## How close the robot came to things", 1)[1].split("| Network | Family | worlds | ", 1)[1]
    kinds = [k.strip() for k in header.split("\n", 1)[0].strip(" |").split("|")]
    assert kinds[0] == "wall"
    for net, family, worlds, *values in rows:
        if net == "demonstrator":
            cell = study / "trials-demonstrator" / f"{family}-{worlds}"
        else:
            cell = study / ("trials" if worlds == "profile" else "trials-full") / names[net] / f"{family}-fused"
        trials = json.loads((cell / "trials.json").read_text())
        for kind, text in zip(kinds, values):
            gaps = [r["closest_m"][kind] for r in trials["results"] if kind in r["closest_m"]]
            assert text == (f"{np.median(gaps):.2f} ({np.percentile(gaps, 10):.2f})" if gaps else "–")
        if net == "demonstrator":
            assert (
                trials["policy"] == "demonstrator"
                and f"{trials['successes']}/{trials['trials']} {family} ({worlds})" in report
            )
    demonstrator = json.loads((study / "trials-demonstrator" / "known-profile" / "trials.json").read_text())
    ours = json.loads((study / "trials" / "netemb" / "known-fused" / "trials.json").read_text())
    assert [r["seed"] for r in demonstrator["results"]] == [r["seed"] for r in ours["results"]]  # the same worlds


def test_full_length_trials_drive_every_net_in_each_familys_default_worlds(study):
    rows = _table((study / "report.md").read_text(), "## Closed-loop trials in full-length worlds")
    assert [(r[0], r[2]) for r in rows] == [
        (n, f) for n in ("NetEmb", "NetConEmb", "NetGated") for f in ("known", "unknown")
    ]
    for row, (net, family) in zip(
        rows, [(n, f) for n in ("netemb", "netconemb", "netgated") for f in ("known", "unknown")]
    ):
        trials = json.loads((study / "trials-full" / net / f"{family}-fused" / "trials.json").read_text())
        assert row[3] == f"{trials['successes']}/{trials['trials']}"
        assert trials["settings"]["world_params"]["length_m"][0] >= 7.0  # the family's defaults, not the profile's
    assert "the **headline** block" in (study / "report.md").read_text()


def test_trials_on_onnx_runtime_export_each_net_once_side_by_side_before_the_cells_start(study, tmp_path):
    pytest.importorskip("onnxruntime")
    from fusionnav.export.trial_policy import trial_policy_maker
    from fusionnav.reproduce.pipeline import _camera, _prepare_trial_policies

    runs = []
    for net in ("netemb", "netgated"):  # copies: the study's own runs stay as its trials drove them
        runs.append(tmp_path / net)
        shutil.copytree(study / "runs" / net, runs[-1])
    tiny = Study(resolve_profile("tiny", ["trials.backend=auto"]), study)
    _prepare_trial_policies(tiny, runs, _camera(tiny))
    camera_hw = tiny.profile.record.camera_hw
    exports = [run / "onnx" / f"trials-{camera_hw[0]}x{camera_hw[1]}.onnx" for run in runs]
    written = [path.stat().st_mtime_ns for path in exports]
    for run in runs:  # what each trial cell then drives: the export, not a new one
        assert trial_policy_maker(run, camera_hw)().backend["name"] == "onnx"
    assert [path.stat().st_mtime_ns for path in exports] == written


def test_bad_study_settings_are_refused_before_anything_runs(tmp_path, capsys):
    for setting in (
        "trials.per_cell=0",
        "dagger.net=bogus",
        "trials.seed_start=5",
        "trials.modalities=sonar",
        "train.lr_schedule=linear",
        "record.camera_pitch_deg=90",
        "record.camera_height_m=0",
    ):
        assert main(["reproduce", "--profile", "tiny", "--out", str(tmp_path / "x"), "--set", setting]) == 2
        err = capsys.readouterr().err
        assert err.startswith("fusionnav: error:")
        if setting.startswith("record.camera"):  # named, with the range it takes
            assert setting.split("=")[0] in err and "[" in err, err
        assert not (tmp_path / "x").exists()


def test_the_targets_table_says_by_how_many_points_each_missed_cell_falls_short():
    from fusionnav.reproduce.report import targets_markdown

    def cell(net, family, successes, failures):
        return dict(
            worlds="profile", net=net, family=family, modality="fused", successes=successes, trials=50,
            success_rate=successes / 50, failures=failures,
        )  # fmt: skip

    cells = [
        cell("netemb", "known", 46, {"walker": 4}),
        cell("netconemb", "known", 44, {"wall_corner": 4, "walker": 2}),
        cell("netgated", "unknown", 42, {"obstacle": 8}),
    ]
    rows = {line.split(" | ")[1]: line for line in targets_markdown(cells) if line.startswith("| every net")}
    assert "| yes |" in rows["NetEmb, known"]
    assert "no, 2 points short | 4 wall_corner, 2 walker |" in rows["NetConEmb, known"]
    assert "no, 1 point short | 8 obstacle |" in rows["NetGated, unknown"]
    assert "3 of 4 target cells missed." in targets_markdown(cells)  # and the best net's 95 %


def test_the_headline_counts_points_from_the_bar_in_the_right_number():
    from fusionnav.reproduce.report import _points_from_bar

    assert _points_from_bar(0.94) == "-1 point from the bar"
    assert _points_from_bar(0.88) == "-7 points from the bar"
    assert _points_from_bar(0.96) == "+1 point from the bar" and _points_from_bar(0.95) == "+0 points from the bar"
