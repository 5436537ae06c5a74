"""Every bad input a user can give, by command: each is refused at once, with exit status 2, one line on
stderr that starts `fusionnav: error:`, and nothing in the output directory that looks complete.

The cases run the CLI's `main(argv)` in this process; a FIFO is read under an alarm, so a command that
opened one instead of refusing it fails the test instead of hanging it."""

import importlib.util
import json
import shutil
import signal
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from fusionnav.cli import main
from fusionnav.data.episodes import DatasetError
from fusionnav.data.synthetic import write_synthetic_dataset

# files whose presence says that a command finished something
COMPLETE_NAMES = {
    "trials.json",
    "report.md",
    "model.safetensors",
    "model.onnx",
    "table2.json",
    "table3.json",
    "saliency.json",
    "lr_search.md",
}


@pytest.fixture(scope="module", autouse=True)
def imported():
    """The heavy imports happen once, outside the cases' alarm."""
    pytest.importorskip("torch")
    import fusionnav.reproduce.pipeline  # noqa: F401  (torch, Lightning, matplotlib)
    import fusionnav.sim.cli  # noqa: F401


@contextmanager
def alarm(seconds: int = 30):
    def hung(signum, frame):
        raise TimeoutError(f"the command hung for {seconds} s")

    previous = signal.signal(signal.SIGALRM, hung)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def files_under(path: Path) -> set[Path]:
    return {p for p in path.rglob("*") if p.is_file()} if path.is_dir() else set()


def assert_refused(capsys, argv: list[str], out: Path | None = None, says: str = "", quiet: bool = False) -> str:
    """Run the command; assert exit 2, one `fusionnav: error:` line on stderr (with `quiet`, nothing on stdout
    either), and no new complete output."""
    out = Path(out) if out else None
    before = files_under(out) if out else set()
    capsys.readouterr()
    with alarm():
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exit_:  # argparse
            code = exit_.code
    printed, err = capsys.readouterr()
    lines = err.strip("\n").splitlines()
    assert code == 2, f"exit {code}, stderr: {err}"
    assert not (quiet and printed), f"stdout before the error: {printed}"
    assert len(lines) == 1 and lines[0].startswith("fusionnav: error: "), err
    assert says.lower() in lines[0].lower(), lines[0]
    if out is not None:
        new = files_under(out) - before
        complete = [p for p in new if p.name in COMPLETE_NAMES or p.suffix == ".onnx"]
        complete += [p for p in new if p.name == "meta.json" and json.loads(p.read_text()).get("status") == "complete"]
        assert not complete, complete
    return lines[0]


# ---- shared inputs ------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """A small good dataset, never changed by a case."""
    return write_synthetic_dataset(tmp_path_factory.mktemp("good") / "data", episodes=4, frames_per_episode=6)


@pytest.fixture
def spoilt(data, tmp_path):
    """A copy of the good dataset for a case to break."""
    copy = tmp_path / "data"
    shutil.copytree(data, copy)
    return copy


@pytest.fixture
def run_copy(tiny_run, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(tiny_run, copy)
    return copy


@pytest.fixture(scope="module")
def nan_run(tiny_run, tmp_path_factory):
    from safetensors.torch import load_file, save_file

    run = tmp_path_factory.mktemp("nan") / "run"
    shutil.copytree(tiny_run, run)
    weights = load_file(str(run / "model.safetensors"))
    first = next(k for k, v in weights.items() if v.is_floating_point())
    weights[first] = weights[first].clone().fill_(float("nan"))
    save_file(weights, str(run / "model.safetensors"))
    return run


def onnx_file(path: Path, metadata: str | None) -> Path:
    """An ONNX model (one Identity node) holding `metadata` under fusionnav's key."""
    onnx = pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime")
    from onnx import TensorProto, helper

    graph = helper.make_graph(
        [helper.make_node("Identity", ["x"], ["y"])],
        "g",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    if metadata is not None:
        entry = model.metadata_props.add()
        entry.key, entry.value = "fusionnav", metadata
    onnx.save(model, str(path))
    return path


def edit_json(path: Path, change) -> None:
    path.write_text(json.dumps(change(json.loads(path.read_text()))))


def fifo(path: Path) -> Path:
    path.unlink(missing_ok=True)
    import os

    os.mkfifo(path)
    return path


def first_episode(dataset: Path) -> Path:
    return sorted((dataset / "episodes").iterdir())[0]


TRAIN = ["train", "--model", "netemb", "--no-progress", "--loader-workers", "0", "--epochs", "1"]


# ---- train: options -----------------------------------------------------------------------------------------------

TRAIN_OPTIONS = {
    "loader_workers_negative": (["--loader-workers", "-1"], "--loader-workers"),
    "loader_workers_not_a_number": (["--loader-workers", "abc"], "--loader-workers"),
    "plateau_factor_above_1": (["--plateau-factor", "1.5"], "--plateau-factor"),
    "plateau_factor_0": (["--plateau-factor", "0"], "--plateau-factor"),
    "max_depth_0": (["--max-depth-m", "0"], "--max-depth-m"),
    "max_depth_negative": (["--max-depth-m", "-6"], "--max-depth-m"),
    "max_depth_nan": (["--max-depth-m", "nan"], "--max-depth-m"),
    "accelerator_tpu": (["--accelerator", "tpu"], "--accelerator"),
    "lr_search_epochs_0": (["--lr-search-epochs", "0"], "--lr-search-epochs"),
    "early_stopping_negative": (["--early-stopping-patience", "-1"], "--early-stopping-patience"),
    "plateau_patience_negative": (["--plateau-patience", "-2"], "--plateau-patience"),
    "input_hw_negative": (["--input-hw", "-45", "80"], "input size"),
    "input_hw_zero": (["--input-hw", "0", "80"], "input size"),
    "input_hw_one_number": (["--input-hw", "45"], "--input-hw"),
    "embed_dim_negative": (["--model-config", '{"embed_dim": -1}'], "embed_dim"),
    "trunk_channels_string": (["--model-config", '{"trunk_channels": "abc"}'], "trunk_channels"),
    "trunk_width_negative": (["--model-config", '{"trunk_channels": [8, -16, 16, 16]}'], "trunk_channels"),
    "head_dims_float": (["--model-config", '{"head_dims": [3.5]}'], "head_dims"),
    "model_config_list": (["--model-config", "[1, 2]"], "--model-config"),
    "model_config_not_json": (["--model-config", "{not json"], "--model-config"),
    "model_config_unknown_key": (["--model-config", '{"bogus": 3}'], "bogus"),
    "model_dropout_1_5": (["--model-config", '{"dropout": 1.5}'], "dropout"),
    "lr_negative": (["--lr", "-1"], "--lr"),
    "lr_nan": (["--lr", "nan"], "--lr"),
    "lr_inf": (["--lr", "inf"], "--lr"),
    "lr_word": (["--lr", "fast"], "--lr"),
    "batch_size_0": (["--batch-size", "0"], "--batch-size"),
    "epochs_0": (["--epochs", "0"], "--epochs"),
    "modality_dropout_1": (["--modality-dropout", "1"], "--modality-dropout"),
    "mirror_2": (["--mirror", "2"], "--mirror"),
    "color_jitter_negative": (["--color-jitter", "-0.1"], "--color-jitter"),
    "color_jitter_1": (["--color-jitter", "1"], "--color-jitter"),
    "color_shuffle_1_5": (["--color-shuffle", "1.5"], "--color-shuffle"),
    "weight_ema_1": (["--weight-ema", "1"], "--weight-ema"),
    "weight_ema_negative": (["--weight-ema", "-0.5"], "--weight-ema"),
    "turn_label_sigma_negative": (["--turn-label-sigma", "-0.1"], "--turn-label-sigma"),
    "depth_resize_bogus": (["--depth-resize", "bilinear"], "--depth-resize"),
    "keep_epochs_negative": (["--keep-epochs", "-1"], "--keep-epochs"),
    "val_fraction_0": (["--val-fraction", "0"], "--val-fraction"),
    "fractions_sum_above_1": (["--val-fraction", "0.6", "--test-fraction", "0.6"], "sum"),
    "weight_decay_negative": (["--weight-decay", "-1"], "--weight-decay"),
    "turn_weight_nan": (["--turn-weight", "nan"], "--turn-weight"),
    "view_ray_weight_negative": (["--view-ray-weight", "-1"], "--view-ray-weight"),
    "threads_negative": (["--threads", "-1"], "--threads"),
    "seed_negative": (["--seed", "-1"], "--seed"),
    "lr_grid_zero": (["--lr-grid", "0"], "--lr-grid"),
    "lr_grid_negative": (["--lr-grid", "-1e-4", "1e-3"], "--lr-grid"),
    "model_bogus": (["--model", "bogus"], "--model"),
    "depth_encoding_bogus": (["--depth-encoding", "log"], "--depth-encoding"),
    "data_in_memory_bogus": (["--data-in-memory", "maybe"], "--data-in-memory"),
    "logger_bogus": (["--logger", "wandb"], "--logger"),
}


@pytest.mark.parametrize("case", TRAIN_OPTIONS)
def test_train_refuses_option(case, data, tmp_path, capsys):
    flags, says = TRAIN_OPTIONS[case]
    out = tmp_path / "run"
    assert_refused(capsys, [*TRAIN, "--data", data, "--out", out, *flags], out, says)
    assert not out.exists()


@pytest.mark.parametrize("command", ["train", "lr-search", "reproduce"])
def test_logger_tensorboard_without_tensorboard_installed_names_the_extra_before_any_work(
    command, data, tmp_path, capsys, monkeypatch
):
    find_spec = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "tensorboard" else find_spec(name, *a)
    )
    out = tmp_path / "out"
    flags = ["--profile", "tiny"] if command == "reproduce" else ["--model", "netemb", "--data", data]
    assert_refused(
        capsys, [command, *flags, "--out", out, "--logger", "tensorboard"], out, "pip install 'fusionnav[logs]'"
    )
    assert not out.exists()


@pytest.mark.parametrize("command", ["lr-search", "ablate"])
def test_other_training_commands_refuse_bad_options(command, data, tmp_path, capsys):
    flags = ["--model", "netemb"] if command == "lr-search" else []
    out = tmp_path / "out"
    argv = [command, *flags, "--data", data, "--out", out, "--lr-search-epochs", "0"]
    assert_refused(capsys, argv, out, "--lr-search-epochs")


MODELS_OPTIONS = {
    "input_hw_zero": (["--input-hw", "0", "80"], "--input-hw"),
    "input_hw_negative": (["--input-hw", "-45", "80"], "--input-hw"),
    "input_hw_one_number": (["--input-hw", "45"], "--input-hw"),
    "input_hw_word": (["--input-hw", "45", "wide"], "--input-hw"),
    "input_hw_too_small_for_the_trunk": (["--input-hw", "2", "2"], "too small"),
}


@pytest.mark.parametrize("case", MODELS_OPTIONS)
def test_models_refuses_option_before_it_prints_anything(case, capsys):
    flags, says = MODELS_OPTIONS[case]
    assert_refused(capsys, ["models", *flags], says=says, quiet=True)


# ---- train: paths and the dataset it reads ---------------------------------------------------------------------


def test_train_refuses_missing_dataset(tmp_path, capsys):
    assert_refused(capsys, [*TRAIN, "--data", tmp_path / "none", "--out", tmp_path / "run"], says="does not exist")


def test_train_refuses_a_file_as_dataset(tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    assert_refused(capsys, [*TRAIN, "--data", tmp_path / "file", "--out", tmp_path / "run"])


def test_train_refuses_a_directory_that_is_no_dataset(tmp_path, capsys):
    (tmp_path / "plain").mkdir()
    assert_refused(capsys, [*TRAIN, "--data", tmp_path / "plain", "--out", tmp_path / "run"], says="dataset")


def test_train_refuses_out_that_is_a_file(data, tmp_path, capsys):
    (tmp_path / "run").write_text("x")
    assert_refused(capsys, [*TRAIN, "--data", data, "--out", tmp_path / "run"], says="not a directory")


def test_train_refuses_out_inside_the_dataset(spoilt, capsys):
    out = spoilt / "episodes" / "myrun"
    assert_refused(capsys, [*TRAIN, "--data", spoilt, "--out", out], says="inside the dataset")
    assert not out.exists()


def test_train_refuses_out_that_is_the_dataset(spoilt, capsys):
    assert_refused(capsys, [*TRAIN, "--data", spoilt, "--out", spoilt], spoilt, says="overlaps")


def test_train_refuses_a_dataset_around_its_out(spoilt, capsys):
    (spoilt / "runs").mkdir()
    assert_refused(capsys, [*TRAIN, "--data", spoilt, "--out", spoilt / "runs" / "a"], says="inside the dataset")


DATASET_DAMAGE = {
    "marker_is_a_list": (lambda d: (d / "dataset.json").write_text("[1, 2]"), "JSON object"),
    "marker_not_json": (lambda d: (d / "dataset.json").write_text("{"), "not valid JSON"),
    "marker_version_string": (lambda d: edit_json(d / "dataset.json", lambda m: {**m, "version": "1"}), "version"),
    "marker_version_future": (lambda d: edit_json(d / "dataset.json", lambda m: {**m, "version": 99}), "upgrade"),
    "marker_format_foreign": (lambda d: edit_json(d / "dataset.json", lambda m: {**m, "format": "x"}), "format"),
    "marker_is_a_directory": (lambda d: ((d / "dataset.json").unlink(), (d / "dataset.json").mkdir()), "dataset"),
    "episodes_is_a_file": (lambda d: (shutil.rmtree(d / "episodes"), (d / "episodes").write_text("x")), "episodes"),
    "no_episodes": (lambda d: [shutil.rmtree(p) for p in (d / "episodes").iterdir()], "no frames"),
    "two_episodes_only": (lambda d: [shutil.rmtree(p) for p in sorted((d / "episodes").iterdir())[:2]], "at least 3"),
}


@pytest.mark.parametrize("case", DATASET_DAMAGE)
def test_train_refuses_damaged_dataset(case, spoilt, tmp_path, capsys):
    damage, says = DATASET_DAMAGE[case]
    damage(spoilt)
    out = tmp_path / "run"
    assert_refused(capsys, [*TRAIN, "--data", spoilt, "--out", out], out, says)


def _meta(change):
    return lambda episode: edit_json(episode / "meta.json", change)


EPISODE_DAMAGE = {
    "meta_is_a_list": (lambda e: (e / "meta.json").write_text("[]"), "meta.json"),
    "meta_not_json": (lambda e: (e / "meta.json").write_text("{"), "meta.json"),
    "meta_missing": (lambda e: (e / "meta.json").unlink(), "meta.json is missing"),
    "meta_without_source": (_meta(lambda m: {k: v for k, v in m.items() if k != "source"}), "source"),
    "color_shape_zero": (_meta(lambda m: {**m, "color_shape": [0, 80, 3]}), "color_shape"),
    "color_shape_string": (_meta(lambda m: {**m, "color_shape": ["45", 80, 3]}), "color_shape"),
    "color_shape_four_channels": (_meta(lambda m: {**m, "color_shape": [45, 80, 4]}), "color_shape"),
    "depth_shape_other_size": (_meta(lambda m: {**m, "depth_shape": [40, 80]}), "depth_shape"),
    "depth_scale_text": (_meta(lambda m: {**m, "depth_scale_m": "mm"}), "depth_scale_m"),
    "depth_scale_negative": (_meta(lambda m: {**m, "depth_scale_m": -0.001}), "depth_scale_m"),
    "depth_scale_zero": (_meta(lambda m: {**m, "depth_scale_m": 0}), "depth_scale_m"),
    "status_unknown": (_meta(lambda m: {**m, "status": "maybe"}), "status"),
    "frame_count_text": (_meta(lambda m: {**m, "frames": "six"}), "frames"),
    "frame_count_disagrees": (_meta(lambda m: {**m, "frames": 99}), "99 frames"),
    "unfinished": (_meta(lambda m: {**m, "status": "recording"}), "unfinished"),
    "extra_is_a_list": (_meta(lambda m: {**m, "extra": []}), "extra"),
    "view_rays_is_a_number": (_meta(lambda m: {**m, "view_rays": 3}), "view_rays"),
    "frames_csv_missing": (lambda e: (e / "frames.csv").unlink(), "frames.csv is missing"),
    "frames_csv_without_header": (lambda e: (e / "frames.csv").write_text("1,2,3\n"), "header"),
    "frames_csv_bad_row": (
        lambda e: (e / "frames.csv").write_text((e / "frames.csv").read_text() + "a,b,c\n"),
        "malformed",
    ),
    "frames_csv_nan_label": (
        lambda e: (e / "frames.csv").write_text((e / "frames.csv").read_text() + "9.0,nan,0.1\n"),
        "NaN",
    ),
    "color_missing": (lambda e: (e / "color.u8").unlink(), "color.u8 is missing"),
    "depth_missing_a_frame": (
        lambda e: (e / "depth.u16").write_bytes((e / "depth.u16").read_bytes()[: -45 * 80 * 2]),
        "depth.u16 holds 5 frames",
    ),
    "color_is_a_directory": (lambda e: ((e / "color.u8").unlink(), (e / "color.u8").mkdir()), "directory"),
}


@pytest.mark.parametrize("case", EPISODE_DAMAGE)
def test_train_refuses_damaged_episode(case, spoilt, tmp_path, capsys):
    damage, says = EPISODE_DAMAGE[case]
    episode = first_episode(spoilt)
    damage(episode)
    out = tmp_path / "run"
    line = assert_refused(capsys, [*TRAIN, "--data", spoilt, "--out", out], out, says)
    assert episode.name in line


FIFO_IN_DATASET = {
    "dataset_json": lambda d: fifo(d / "dataset.json"),
    "meta_json": lambda d: fifo(first_episode(d) / "meta.json"),
    "frames_csv": lambda d: fifo(first_episode(d) / "frames.csv"),
    "color_u8": lambda d: fifo(first_episode(d) / "color.u8"),
}


@pytest.mark.parametrize("case", FIFO_IN_DATASET)
def test_a_fifo_in_a_dataset_is_refused_not_read(case, spoilt, tmp_path, capsys):
    FIFO_IN_DATASET[case](spoilt)
    assert_refused(capsys, [*TRAIN, "--data", spoilt, "--out", tmp_path / "run"], says="not a regular file")
    assert_refused(capsys, ["data", "info", spoilt], says="not a regular file") if case == "dataset_json" else None


# ---- train: resuming a run ------------------------------------------------------------------------------------


RUN_DAMAGE = {
    "config_is_a_list": (lambda r: (r / "config.json").write_text("[]"), "JSON object"),
    "config_not_json": (lambda r: (r / "config.json").write_text('{"model": '), "not valid JSON"),
    "config_lr_negative": (
        lambda r: edit_json(r / "config.json", lambda c: {**c, "training": {**c["training"], "lr": -1}}),
        "training.lr",
    ),
    "config_lr_text": (
        lambda r: edit_json(r / "config.json", lambda c: {**c, "training": {**c["training"], "lr": "fast"}}),
        "training.lr",
    ),
    "config_without_model": (
        lambda r: edit_json(r / "config.json", lambda c: {k: v for k, v in c.items() if k != "model"}),
        "model",
    ),
    "config_without_input": (
        lambda r: edit_json(r / "config.json", lambda c: {k: v for k, v in c.items() if k != "input"}),
        "input",
    ),
    "config_input_hw_negative": (
        lambda r: edit_json(r / "config.json", lambda c: {**c, "input": {**c["input"], "input_hw": [-1, 80]}}),
        "input_hw",
    ),
    "config_status_unknown": (lambda r: edit_json(r / "config.json", lambda c: {**c, "status": "done?"}), "status"),
    "config_is_a_fifo": (lambda r: fifo(r / "config.json"), "not a regular file"),
}


@pytest.mark.parametrize("case", RUN_DAMAGE)
def test_train_refuses_to_resume_a_damaged_run(case, run_copy, toy_data, capsys, tiny_net):
    damage, says = RUN_DAMAGE[case]
    damage(run_copy)
    argv = [*TRAIN, "--data", toy_data, "--out", run_copy, "--input-hw", "45", "80"]
    assert_refused(capsys, [*argv, "--model-config", json.dumps(tiny_net)], says=says)


@pytest.mark.parametrize("case", ["config_is_a_list", "config_lr_negative", "config_without_model"])
def test_evaluate_refuses_a_damaged_run(case, run_copy, toy_data, capsys):
    RUN_DAMAGE[case][0](run_copy)
    assert_refused(capsys, ["evaluate", run_copy, "--data", toy_data, "--no-progress"], says="config.json")


LR_SEARCH_DAMAGE = {
    "not_json": (lambda p: p.write_text("{"), "not valid JSON"),
    "a_list": (lambda p: p.write_text("[]"), "JSON object"),
    "no_losses": (lambda p: p.write_text('{"model": "netemb"}'), "losses"),
    "loss_text": (lambda p: p.write_text('{"model": "netemb", "train_loss_by_lr": {"0.001": "low"}}'), "loss"),
    "rate_text": (lambda p: p.write_text('{"model": "netemb", "train_loss_by_lr": {"fast": 0.1}}'), "rate"),
    "rate_negative": (lambda p: p.write_text('{"model": "netemb", "train_loss_by_lr": {"-1": 0.1}}'), "rate"),
    "a_fifo": (fifo, "not a regular file"),
}


@pytest.mark.parametrize("case", LR_SEARCH_DAMAGE)
def test_lr_search_refuses_a_damaged_state(case, data, tmp_path, capsys):
    damage, says = LR_SEARCH_DAMAGE[case]
    out = tmp_path / "search"
    out.mkdir()
    damage(out / "lr_search.json")
    argv = ["lr-search", "--model", "netemb", "--data", data, "--out", out, "--loader-workers", "0", "--no-progress"]
    assert_refused(capsys, argv, out, says)


# ---- sim record, sim show, sim dagger --------------------------------------------------------------------------

RECORD = ["sim", "record", "--no-progress", "--camera-hw", "36", "64"]

RECORD_OPTIONS = {
    "episodes_0": (["--episodes", "0"], "--episodes"),
    "episodes_negative": (["--episodes", "-3"], "--episodes"),
    "episodes_word": (["--episodes", "many"], "--episodes"),
    "seed_negative": (["--episodes", "1", "--seed-start", "-1"], "--seed-start"),
    "seeds_into_trial_block": (["--episodes", "5", "--seed-start", "999998"], "below 1,000,000"),
    "workers_0": (["--episodes", "1", "--workers", "0"], "--workers"),
    "noise_above_1": (["--episodes", "1", "--noise-probability", "2"], "--noise-probability"),
    "noise_nan": (["--episodes", "1", "--noise-probability", "nan"], "--noise-probability"),
    "camera_width_0": (["--episodes", "1", "--camera-hw", "36", "0"], "--camera-hw"),
    "camera_height_huge": (["--episodes", "1", "--camera-hw", "100000", "64"], "resolution"),
    "camera_hw_one_number": (["--episodes", "1", "--camera-hw", "36"], "--camera-hw"),
    "family_bogus": (["--episodes", "1", "--family", "moon"], "family"),
    "steering_bogus": (["--episodes", "1", "--steering", "wild"], "--steering"),
    "shadow_negative": (["--episodes", "1", "--obstacle-shadow-m", "-1"], "--obstacle-shadow-m"),
    "person_berth_nan": (["--episodes", "1", "--person-berth-m", "nan"], "--person-berth-m"),
    "walkers_bogus": (["--episodes", "1", "--walkers", "blind"], "--walkers"),
    "approach_negative": (["--episodes", "1", "--approach-m", "-1"], "--approach-m"),
    "shadow_nan": (["--episodes", "1", "--obstacle-shadow-m", "nan"], "--obstacle-shadow-m"),
    "berth_negative": (["--episodes", "1", "--obstacle-berth-m", "-0.1"], "--obstacle-berth-m"),
}


@pytest.mark.parametrize("case", RECORD_OPTIONS)
def test_sim_record_refuses_option(case, tmp_path, capsys):
    flags, says = RECORD_OPTIONS[case]
    out = tmp_path / "data"
    assert_refused(capsys, [*RECORD, "--out", out, *flags], out, says)


WORLD_PARAMS = {
    "length_huge": ("length_m=1e7", "length_m"),
    "length_inf": ("length_m=inf", "length_m"),
    "length_too_short": ("length_m=1", "length_m"),
    "min_gap_nan": ("min_gap_m=nan", "min_gap_m"),
    "min_gap_narrow": ("min_gap_m=0.1", "min_gap_m"),
    "spacing_nan": ("obstacle_spacing_m=nan", "obstacle_spacing_m"),
    "spacing_zero": ("obstacle_spacing_m=0", "obstacle_spacing_m"),
    "start_clear_negative": ("start_clear_m=-100", "start_clear_m"),
    "start_clear_whole_corridor": ("start_clear_m=50", "start_clear_m"),
    "goal_clear_negative": ("goal_clear_m=-1", "goal_clear_m"),
    "unknown_key": ("bogus=1", "bogus"),
    "no_value": ("length_m", "KEY=VALUE"),
    "width_text": ("width_m=abc", "width_m"),
    "width_reversed": ("width_m=2,1", "width_m"),
    "width_huge": ("width_m=1,50", "width_m"),
    "turns_three_numbers": ("turns=1,2,3", "turns"),
    "turns_many": ("turns=0,100", "turns"),
    "walker_fraction_2": ("walker_fraction=2", "walker_fraction"),
    "obstacle_kind_sofa": ("obstacle_kinds=sofa", "sofa"),
    "turn_angle_120": ("turn_angle_deg=120", "turn_angle_deg"),
    "wall_low": ("wall_height_m=0.2", "wall_height_m"),
    "density_negative": ("obstacle_density_per_m=-1", "obstacle_density_per_m"),
    "heading_jitter_nan": ("start_heading_jitter_deg=nan", "start_heading_jitter_deg"),
    "lateral_jitter_wide": ("start_lateral_jitter_m=2", "start_lateral_jitter_m"),
    "light_negative": ("light_intensity=-1,1", "light_intensity"),
}


@pytest.mark.parametrize("case", WORLD_PARAMS)
def test_sim_record_refuses_world_parameter(case, tmp_path, capsys):
    param, says = WORLD_PARAMS[case]
    out = tmp_path / "data"
    assert_refused(capsys, [*RECORD, "--episodes", "1", "--out", out, "--world-param", param], out, says)


@pytest.mark.parametrize("case", ["length_huge", "min_gap_nan", "start_clear_negative"])
def test_sim_show_and_navigate_refuse_world_parameter(case, tiny_run, tmp_path, capsys):
    param, says = WORLD_PARAMS[case]
    assert_refused(capsys, ["sim", "show", "--out", tmp_path / "w.png", "--world-param", param], says=says)
    argv = ["navigate", tiny_run, "--trials", "1", "--out", tmp_path / "nav", "--no-progress", "--world-param", param]
    assert_refused(capsys, argv, tmp_path / "nav", says)


def test_sim_record_refuses_out_that_is_a_file(tmp_path, capsys):
    (tmp_path / "data").write_text("x")
    assert_refused(capsys, [*RECORD, "--episodes", "1", "--out", tmp_path / "data"], says="not a directory")


def test_sim_record_refuses_out_inside_a_dataset(spoilt, capsys):
    inner = spoilt / "episodes" / "inner"
    assert_refused(capsys, [*RECORD, "--episodes", "1", "--out", inner], says="inside the dataset")
    assert not inner.exists()


def test_sim_record_refuses_a_dataset_of_another_image_size(spoilt, capsys):
    line = assert_refused(capsys, [*RECORD, "--episodes", "1", "--out", spoilt], spoilt, "45x80")
    assert "36x64" in line


def test_sim_record_refuses_a_directory_that_is_no_dataset(tmp_path, capsys):
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "todo.txt").write_text("x")
    assert_refused(capsys, [*RECORD, "--episodes", "1", "--out", tmp_path / "notes"], says="not a fusionnav dataset")


def test_sim_record_refuses_a_fifo_as_dataset_marker(tmp_path, capsys):
    (tmp_path / "data").mkdir()
    fifo(tmp_path / "data" / "dataset.json")
    assert_refused(capsys, [*RECORD, "--episodes", "1", "--out", tmp_path / "data"], says="not a regular file")


def test_sim_show_refuses_out_that_is_not_png(tmp_path, capsys):
    assert_refused(capsys, ["sim", "show", "--out", tmp_path / "w.jpg"], says=".png")


DAGGER_OPTIONS = {
    "beta_2": (["--beta", "2"], "--beta"),
    "beta_nan": (["--beta", "nan"], "--beta"),
    "time_limit_0": (["--time-limit-factor", "0"], "--time-limit-factor"),
    "threads_0": (["--threads", "0"], "--threads"),
    "episodes_0": (["--episodes", "0"], "--episodes"),
    "shadow_negative": (["--obstacle-shadow-m", "-0.1"], "--obstacle-shadow-m"),
    "berth_nan": (["--obstacle-berth-m", "nan"], "--obstacle-berth-m"),
    "person_berth_negative": (["--person-berth-m", "-0.1"], "--person-berth-m"),
}


@pytest.mark.parametrize("case", DAGGER_OPTIONS)
def test_sim_dagger_refuses_option(case, tiny_run, tmp_path, capsys):
    flags, says = DAGGER_OPTIONS[case]
    argv = ["sim", "dagger", tiny_run, "--episodes", "1", "--out", tmp_path / "d", "--no-progress", *flags]
    assert_refused(capsys, argv, tmp_path / "d", says)


def test_sim_dagger_refuses_a_missing_run(tmp_path, capsys):
    argv = ["sim", "dagger", tmp_path / "none", "--episodes", "1", "--out", tmp_path / "d"]
    assert_refused(capsys, argv, says="does not exist")


def test_sim_dagger_refuses_out_inside_the_run(tiny_run, capsys):
    argv = ["sim", "dagger", tiny_run, "--episodes", "1", "--out", Path(tiny_run) / "dagger"]
    assert_refused(capsys, argv, says="overlaps")


# ---- navigate ------------------------------------------------------------------------------------------------------

NAVIGATE_OPTIONS = {
    "trials_0": (["--trials", "0"], "--trials"),
    "seed_in_recording_block": (["--seed-start", "5"], "trial seeds"),
    "modality_bogus": (["--modality", "sonar"], "modality"),
    "threads_0": (["--threads", "0"], "--threads"),
    "workers_0": (["--workers", "0"], "--workers"),
    "video_negative": (["--video", "-1"], "--video"),
    "route_flag_without_demonstrator": (["--walkers", "seen"], "with --demonstrator"),
    "person_berth_negative": (["--person-berth-m", "-1"], "--person-berth-m"),
    "failure_filter_without_video": (["--failure-filter", "obstacle"], "--video"),
    "time_limit_nan": (["--time-limit-factor", "nan"], "--time-limit-factor"),
    "time_limit_negative": (["--time-limit-factor", "-1"], "--time-limit-factor"),
    "plot_trials_negative": (["--plot-trials", "-1"], "--plot-trials"),
    "camera_width_0": (["--camera-hw", "36", "0"], "--camera-hw"),
    "family_bogus": (["--family", "moon"], "family"),
    "backend_bogus": (["--backend", "bogus"], "backend must be one of auto, onnx, torch"),
}


@pytest.mark.parametrize("case", NAVIGATE_OPTIONS)
def test_navigate_refuses_option(case, tiny_run, tmp_path, capsys):
    flags, says = NAVIGATE_OPTIONS[case]
    out = tmp_path / "nav"
    assert_refused(capsys, ["navigate", tiny_run, "--trials", "1", "--out", out, "--no-progress", *flags], out, says)


def test_navigate_refuses_run_and_demonstrator_together(tiny_run, tmp_path, capsys):
    assert_refused(capsys, ["navigate", tiny_run, "--demonstrator", "--out", tmp_path / "n"], says="exactly one")


def test_navigate_refuses_neither_run_nor_demonstrator(tmp_path, capsys):
    assert_refused(capsys, ["navigate", "--out", tmp_path / "n"], says="exactly one")


def test_navigate_demonstrator_needs_out(capsys):
    assert_refused(capsys, ["navigate", "--demonstrator"], says="--out")


def test_navigate_refuses_out_that_is_a_file(tiny_run, tmp_path, capsys):
    (tmp_path / "nav").write_text("x")
    assert_refused(capsys, ["navigate", tiny_run, "--out", tmp_path / "nav"], says="not a directory")


def test_navigate_refuses_nan_weights(nan_run, tmp_path, capsys):
    out = tmp_path / "nav"
    assert_refused(capsys, ["navigate", nan_run, "--trials", "1", "--out", out, "--no-progress"], out, "NaN")


def test_navigate_refuses_an_unfinished_run(run_copy, tmp_path, capsys):
    edit_json(run_copy / "config.json", lambda c: {**c, "status": "training"})
    assert_refused(capsys, ["navigate", run_copy, "--out", tmp_path / "nav"], says="not finished")


def test_navigate_refuses_a_run_without_config(run_copy, tmp_path, capsys):
    (run_copy / "config.json").unlink()
    assert_refused(capsys, ["navigate", run_copy, "--out", tmp_path / "nav"], says="not a fusionnav run")


def test_navigate_refuses_torch_for_an_onnx_file(tmp_path, capsys):
    (tmp_path / "model.onnx").write_bytes(b"")
    argv = ["navigate", tmp_path / "model.onnx", "--backend", "torch", "--out", tmp_path / "nav"]
    assert_refused(capsys, argv, tmp_path / "nav", says="runs only on ONNX Runtime")


def test_navigate_refuses_a_missing_run(tmp_path, capsys):
    assert_refused(capsys, ["navigate", tmp_path / "none", "--out", tmp_path / "nav"], says="does not exist")


# ---- drive -----------------------------------------------------------------------------------------------------

DRIVE_OPTIONS = {
    "frame_timeout_nan": (["--frame-timeout", "nan"], "--frame-timeout"),
    "frame_timeout_0": (["--frame-timeout", "0"], "--frame-timeout"),
    "frame_timeout_negative": (["--frame-timeout", "-1"], "--frame-timeout"),
    "frame_timeout_inf": (["--frame-timeout", "inf"], "--frame-timeout"),
    "linear_velocity_nan": (["--linear-velocity", "nan"], "--linear-velocity"),
    "linear_velocity_negative": (["--linear-velocity", "-50"], "--linear-velocity"),
    "linear_velocity_huge": (["--linear-velocity", "50"], "--linear-velocity"),
    "speed_nan": (["--speed", "nan"], "--speed"),
    "speed_0": (["--speed", "0"], "--speed"),
    "rate_0": (["--rate", "0"], "--rate"),
    "rate_inf": (["--rate", "inf"], "--rate"),
    "max_angular_negative": (["--max-angular-velocity", "-1"], "--max-angular-velocity"),
    "wheel_radius_0": (["--wheel-radius", "0"], "--wheel-radius"),
    "half_track_nan": (["--half-track", "nan"], "--half-track"),
    "duration_negative": (["--duration", "-1"], "--duration"),
    "ack_timeout_0": (["--ack-timeout", "0"], "--ack-timeout"),
    "fps_0": (["--fps", "0"], "--fps"),
    "camera_hw_word": (["--camera-hw", "big", "640"], "--camera-hw"),
    "camera_hw_0": (["--camera-hw", "0", "640"], "--camera-hw"),
    "modality_bogus": (["--modality", "sonar"], "--modality"),
}


@pytest.mark.parametrize("case", DRIVE_OPTIONS)
def test_drive_refuses_option(case, tiny_run, data, capsys):
    flags, says = DRIVE_OPTIONS[case]
    assert_refused(capsys, ["drive", tiny_run, "--replay", data, "--port", "emulator", *flags], says=says)


def test_drive_refuses_nan_weights(nan_run, data, capsys):
    assert_refused(capsys, ["drive", nan_run, "--replay", data, "--port", "emulator"], says="NaN")


ONNX_METADATA = {
    "corrupt": ("{not json", "corrupt"),
    "missing_input": ('{"model": "netemb", "modality": "fused", "raw_frames": false, "frame_hw": [45, 80]}', "input"),
    "missing_frame_hw": (
        '{"model": "netemb", "modality": "fused", "raw_frames": false, '
        '"input": {"input_hw": [45, 80], "max_depth_m": 6.0}}',
        "frame_hw",
    ),
    "input_hw_negative": (
        '{"model": "netemb", "modality": "fused", "raw_frames": false, "frame_hw": [45, 80], '
        '"input": {"input_hw": [-45, 80], "max_depth_m": 6.0}}',
        "input_hw",
    ),
    "a_list": ("[1, 2]", "corrupt"),
    "none": (None, "not exported by fusionnav"),
}


@pytest.mark.parametrize("case", ONNX_METADATA)
def test_drive_refuses_onnx_with_bad_metadata(case, data, tmp_path, capsys):
    metadata, says = ONNX_METADATA[case]
    model = onnx_file(tmp_path / "policy.onnx", metadata)
    assert_refused(capsys, ["drive", model, "--replay", data, "--port", "emulator"], says=says)


def test_drive_refuses_a_file_that_is_no_onnx_model(data, tmp_path, capsys):
    pytest.importorskip("onnxruntime")
    (tmp_path / "policy.onnx").write_bytes(b"\x00garbage")
    assert_refused(capsys, ["drive", tmp_path / "policy.onnx", "--replay", data, "--port", "emulator"], says="ONNX")


def test_drive_refuses_a_missing_onnx_file(data, tmp_path, capsys):
    pytest.importorskip("onnxruntime")
    assert_refused(capsys, ["drive", tmp_path / "no.onnx", "--replay", data, "--port", "emulator"], says="not exist")


# ---- export, evaluate, saliency ---------------------------------------------------------------------------------


EXPORT_OPTIONS = {
    "frames_0": (["--frames", "0"], "--frames"),
    "tolerance_nan": (["--tolerance", "nan"], "--tolerance"),
    "tolerance_negative": (["--tolerance", "-1"], "--tolerance"),
}


@pytest.mark.parametrize("case", EXPORT_OPTIONS)
def test_export_refuses_option(case, tiny_run, tmp_path, capsys):
    flags, says = EXPORT_OPTIONS[case]
    assert_refused(capsys, ["export", tiny_run, "--out", tmp_path / "m.onnx", *flags], tmp_path, says)


def test_export_refuses_out_in_a_missing_directory(tiny_run, tmp_path, capsys):
    assert_refused(capsys, ["export", tiny_run, "--out", tmp_path / "no" / "m.onnx"], says="existing")


def test_export_refuses_out_that_is_a_directory(tiny_run, tmp_path, capsys):
    assert_refused(capsys, ["export", tiny_run, "--out", tmp_path], says="existing")


def test_export_refuses_nan_weights(nan_run, tmp_path, capsys):
    assert_refused(capsys, ["export", nan_run, "--out", tmp_path / "m.onnx"], tmp_path, "NaN")


def test_export_refuses_a_missing_run(tmp_path, capsys):
    assert_refused(capsys, ["export", tmp_path / "none"], says="does not exist")


def test_export_refuses_parity_data_that_is_no_dataset(tiny_run, tmp_path, capsys):
    (tmp_path / "plain").mkdir()
    argv = ["export", tiny_run, "--out", tmp_path / "m.onnx", "--data", tmp_path / "plain"]
    assert_refused(capsys, argv, tmp_path, "dataset")


def test_evaluate_refuses_a_missing_run(toy_data, tmp_path, capsys):
    assert_refused(capsys, ["evaluate", tmp_path / "none", "--data", toy_data], says="does not exist")


def test_evaluate_refuses_batch_size_0(tiny_run, toy_data, capsys):
    assert_refused(capsys, ["evaluate", tiny_run, "--data", toy_data, "--batch-size", "0"], says="--batch-size")


def test_evaluate_refuses_out_that_is_a_file(tiny_run, toy_data, tmp_path, capsys):
    (tmp_path / "t").write_text("x")
    argv = ["evaluate", tiny_run, "--data", toy_data, "--out", tmp_path / "t"]
    assert_refused(capsys, argv, says="not a directory")


def test_saliency_refuses_frames_0(tiny_run, tmp_path, capsys):
    assert_refused(capsys, ["saliency", tiny_run, "--out", tmp_path / "s", "--frames", "0"], says="--frames")


# ---- data info, data show, data close ------------------------------------------------------------------------


def test_data_info_refuses_a_missing_dataset(tmp_path, capsys):
    assert_refused(capsys, ["data", "info", tmp_path / "none"], says="does not exist")


def test_data_info_refuses_a_marker_that_is_a_list(spoilt, capsys):
    (spoilt / "dataset.json").write_text("[]")
    assert_refused(capsys, ["data", "info", spoilt], says="JSON object")


def test_data_show_refuses_an_unknown_format(data, tmp_path, capsys):
    assert_refused(capsys, ["data", "show", data, "--out", tmp_path / "x.gif"], says=".png")


def test_data_show_refuses_frames_0(data, tmp_path, capsys):
    assert_refused(capsys, ["data", "show", data, "--out", tmp_path / "x.png", "--frames", "0"], says="--frames")


def test_data_show_refuses_an_episode_number_out_of_range(data, tmp_path, capsys):
    assert_refused(capsys, ["data", "show", data, "--out", tmp_path / "x.png", "--episode", "99"], says="no episode")


def test_data_close_refuses_a_directory_that_is_no_dataset(tmp_path, capsys):
    assert_refused(capsys, ["data", "close", tmp_path], says="does not exist")


# ---- import-bag ----------------------------------------------------------------------------------------------------


def test_import_bag_refuses_a_missing_bag(tmp_path, capsys):
    pytest.importorskip("rosbags")
    assert_refused(capsys, ["import-bag", tmp_path / "no.bag", "--out", tmp_path / "data"], says="does not exist")


def test_import_bag_refuses_a_fifo(tmp_path, capsys):
    pytest.importorskip("rosbags")
    bag = fifo(tmp_path / "run.bag")
    assert_refused(capsys, ["import-bag", bag, "--out", tmp_path / "data"], tmp_path / "data", "not a regular file")


def test_import_bag_refuses_a_file_that_is_no_bag(tmp_path, capsys):
    pytest.importorskip("rosbags")
    (tmp_path / "notes.txt").write_text("x")
    assert_refused(capsys, ["import-bag", tmp_path / "notes.txt", "--out", tmp_path / "data"], says="not a ROS bag")


def test_import_bag_refuses_a_directory_that_is_no_bag(tmp_path, capsys):
    pytest.importorskip("rosbags")
    (tmp_path / "dir").mkdir()
    assert_refused(capsys, ["import-bag", tmp_path / "dir", "--out", tmp_path / "data"], says="metadata.yaml")


def test_import_bag_refuses_out_that_is_a_file(tmp_path, capsys):
    (tmp_path / "data").write_text("x")
    assert_refused(capsys, ["import-bag", tmp_path / "a.bag", "--out", tmp_path / "data"], says="not a directory")


def test_import_bag_refuses_out_inside_a_dataset(spoilt, tmp_path, capsys):
    out = spoilt / "episodes" / "inner"
    assert_refused(capsys, ["import-bag", tmp_path / "a.bag", "--out", out], says="inside the dataset")


# ---- reproduce -----------------------------------------------------------------------------------------------------

PROFILE_SETTINGS = {
    "per_cell_0": ("trials.per_cell=0", "per_cell"),
    "per_cell_word": ("trials.per_cell=abc", "per_cell"),
    "dagger_net_bogus": ("dagger.net=bogus", "dagger.net"),
    "dagger_beta_2": ("dagger.beta=2", "dagger.beta"),
    "camera_hw_word": ("record.camera_hw=abc", "camera_hw"),
    "camera_hw_zero": ("record.camera_hw=0,64", "camera_hw"),
    "camera_hw_three": ("record.camera_hw=36,64,3", "camera_hw"),
    "lr_search_epochs_0": ("train.lr_search_epochs=0", "--lr-search-epochs"),
    "max_epochs_0": ("train.max_epochs=0", "--epochs"),
    "batch_size_negative": ("train.batch_size=-1", "--batch-size"),
    "lr_grid_word": ("train.lr_grid=abc", "lr_grid"),
    "lr_grid_negative": ("train.lr_grid=-1e-4", "--lr-grid"),
    "episodes_2": ("record.episodes=2", "record.episodes"),
    "noise_nan": ("record.noise_injection=nan", "noise_injection"),
    "shadow_negative": ("record.obstacle_shadow_m=-1", "obstacle_shadow_m"),
    "berth_negative": ("record.obstacle_berth_m=-1", "obstacle_berth_m"),
    "person_berth_negative": ("record.person_berth_m=-1", "person_berth_m"),
    "walkers_bogus": ("record.walkers=blind", "record.walkers"),
    "approach_nan": ("record.approach_m=nan", "record.approach_m"),
    "walker_approach_negative": ("record.walker_approach_m=-1", "record.walker_approach_m"),
    "record_workers_0": ("record.workers=0", "record.workers"),
    "trial_workers_0": ("trials.workers=0", "trials.workers"),
    "families_bogus": ("trials.families=moon", "family"),
    "modalities_bogus": ("trials.modalities=sonar", "modality"),
    "keep_weights_bogus": ("train.keep_weights=some", "keep_weights"),
    "depth_encoding_bogus": ("train.depth_encoding=log", "depth_encoding"),
    "view_ray_weight_nan": ("train.view_ray_weight=nan", "view_ray_weight"),
    "parallel_0": ("train.parallel=0", "train.parallel"),
    "color_jitter_1": ("train.color_jitter=1", "train.color_jitter"),
    "color_shuffle_negative": ("train.color_shuffle=-0.1", "train.color_shuffle"),
    "weight_ema_1": ("train.weight_ema=1", "train.weight_ema"),
    "turn_label_sigma_nan": ("train.turn_label_sigma_radps=nan", "turn_label_sigma"),
    "depth_resize_bogus": ("train.depth_resize=bilinear", "train.depth_resize"),
    "input_hw_zero": ("nets.input_hw=0,64", "input_hw"),
    "sizes_negative": ('nets.sizes={"embed_dim": -1}', "embed_dim"),
    "sizes_not_object": ("nets.sizes=[1]", "JSON object"),
    "world_length_huge": ('worlds={"known": {"length_m": 1e7}}', "length_m"),
    "world_family_bogus": ('worlds={"moon": {}}', "family"),
    "latency_frames_0": ("latency_frames=0", "latency_frames"),
    "unknown_section": ("bogus.x=1", "bogus"),
    "unknown_field": ("train.bogus=1", "bogus"),
    "no_equals": ("train.max_epochs", "SECTION.FIELD=VALUE"),
}


@pytest.mark.parametrize("case", PROFILE_SETTINGS)
def test_reproduce_refuses_setting_at_once(case, tmp_path, capsys):
    setting, says = PROFILE_SETTINGS[case]
    out = tmp_path / "study"
    assert_refused(
        capsys, ["reproduce", "--profile", "tiny", "--out", out, "--no-progress", "--set", setting], out, says
    )
    assert not (out / "data").exists()  # refused before anything was recorded


def test_reproduce_refuses_out_that_is_a_file(tmp_path, capsys):
    (tmp_path / "study").write_text("x")
    assert_refused(capsys, ["reproduce", "--profile", "tiny", "--out", tmp_path / "study"], says="not a directory")


def _study_with_profile(tmp_path) -> Path:
    from fusionnav.reproduce.profiles import resolve_profile

    study = tmp_path / "study"
    (study / "stages").mkdir(parents=True)
    (study / "profile.json").write_text(json.dumps(resolve_profile("tiny").to_json()))
    return study


STUDY_DAMAGE = {
    "profile_not_json": (lambda s: (s / "profile.json").write_text("{"), "not valid JSON"),
    "profile_a_list": (lambda s: (s / "profile.json").write_text("[]"), "JSON object"),
    "profile_a_fifo": (lambda s: fifo(s / "profile.json"), "not a regular file"),
    "profile_other_settings": (
        lambda s: edit_json(s / "profile.json", lambda p: {**p, "latency_frames": 7}),
        "settings",
    ),
    "stage_marker_not_json": (lambda s: (s / "stages" / "record.json").write_text("{"), "not valid JSON"),
    "stage_marker_a_list": (lambda s: (s / "stages" / "record.json").write_text("[]"), "JSON object"),
    "stage_marker_incomplete": (lambda s: (s / "stages" / "record.json").write_text("{}"), "incomplete"),
}


@pytest.mark.parametrize("case", STUDY_DAMAGE)
def test_reproduce_refuses_a_damaged_study(case, tmp_path, capsys):
    damage, says = STUDY_DAMAGE[case]
    study = _study_with_profile(tmp_path)
    damage(study)
    assert_refused(capsys, ["reproduce", "--profile", "tiny", "--out", study, "--no-progress"], study, says)


def test_reproduce_refuses_a_directory_that_is_no_study(tmp_path, capsys):
    (tmp_path / "study").mkdir()
    (tmp_path / "study" / "notes.txt").write_text("x")
    assert_refused(capsys, ["reproduce", "--out", tmp_path / "study"], says="not a fusionnav study")


# ---- errors from worker processes and the operating system -------------------------------------------------------


class BrokenEpisodes:
    """A dataset whose every sample fails as a damaged episode does, in the loader's worker."""

    def __len__(self):
        return 4

    def __getitem__(self, index):
        raise DatasetError("episode x: color.u8 is missing")


def test_an_error_in_a_loader_worker_reaches_the_user_as_its_own_line():
    torch = pytest.importorskip("torch")
    from fusionnav.checks import one_line

    loader = torch.utils.data.DataLoader(BrokenEpisodes(), num_workers=1)
    with pytest.raises(DatasetError) as caught:  # torch re-raises the worker's error type
        next(iter(loader))
    assert "Traceback" in str(caught.value)  # torch re-raises it with the worker's traceback
    assert one_line(caught.value) == "episode x: color.u8 is missing"


def test_a_permission_error_is_one_line_naming_the_path(monkeypatch, data, tmp_path, capsys):
    def denied(*args, **kwargs):
        raise PermissionError(13, "Permission denied", str(tmp_path / "run" / "config.json"))

    monkeypatch.setattr("fusionnav.train.trainer.train_model", denied)
    line = assert_refused(capsys, [*TRAIN, "--data", data, "--out", tmp_path / "run"], says="permission denied")
    assert "config.json" in line


def test_a_full_disk_is_one_line_naming_the_path(monkeypatch, data, tmp_path, capsys):
    def full(*args, **kwargs):
        raise OSError(28, "No space left on device", str(tmp_path / "run" / "model.safetensors"))

    monkeypatch.setattr("fusionnav.train.trainer.train_model", full)
    line = assert_refused(capsys, [*TRAIN, "--data", data, "--out", tmp_path / "run"], says="no space left")
    assert "model.safetensors" in line


def test_episode_frames_read_back_after_the_suite(data):
    """The shared dataset is untouched by every case above."""
    from fusionnav.data.episodes import list_episodes

    episodes = list_episodes(data)
    assert [len(e) for e in episodes] == [6, 6, 6, 6]
    assert np.asarray(episodes[0].color).shape == (6, 45, 80, 3)
