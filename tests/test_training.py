import csv
import json
import logging
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file

from fusionnav.cli import main
from fusionnav.data.synthetic import write_synthetic_dataset
from fusionnav.errors import UserError
from fusionnav.evaluate.metrics import evaluate_run
from fusionnav.train.curves import read_loss_curve_csv
from fusionnav.train.loop import ImitationModule
from fusionnav.train.lr_search import run_lr_search
from fusionnav.train.trainer import train_model


@pytest.fixture(scope="module")
def trained_run(tiny_config, toy_data, tmp_path_factory):
    return train_model(tiny_config(toy_data, tmp_path_factory.mktemp("runs") / "netemb"))


def test_training_learns_the_turn_far_better_than_predicting_the_mean(trained_run, toy_data):
    metrics = evaluate_run(trained_run, toy_data, progress=False)
    config = json.loads((trained_run / "config.json").read_text())
    from fusionnav.data.dataset import FrameDataset
    from fusionnav.data.transforms import InputConfig

    test = FrameDataset(toy_data, config["data"]["split"]["test"], InputConfig((45, 80)))
    train = FrameDataset(toy_data, config["data"]["split"]["train"], InputConfig((45, 80)))
    mean_predictor_mae = np.abs(test.angular_velocity_radps - train.angular_velocity_radps.mean()).mean()
    assert metrics["mae_radps"] < 0.35 * mean_predictor_mae
    assert metrics["variance_score"] > 0.8


def test_run_directory_holds_weights_config_and_curves(trained_run):
    for name in ("model.safetensors", "config.json", "loss_curve.csv", "loss_curve.png"):
        assert (trained_run / name).is_file(), name
    config = json.loads((trained_run / "config.json").read_text())
    curve = read_loss_curve_csv(trained_run / "loss_curve.csv")
    assert config["status"] == "complete" and len(curve) == config["epochs_run"]
    assert config["best_val_loss"] == pytest.approx(min(r["val_loss"] for r in curve))


def test_split_is_by_episode_and_reproducible(trained_run, toy_data):
    split = json.loads((trained_run / "config.json").read_text())["data"]["split"]
    names = split["train"] + split["val"] + split["test"]
    assert len(names) == len(set(names)) == 8 and all(split.values())
    from fusionnav.data.dataset import load_split

    assert load_split(toy_data, seed=0) == split
    assert load_split(toy_data, seed=1) != split


def test_plateau_schedule_and_early_stopping_trigger_when_nothing_can_be_learned(tiny_config, tmp_path):
    data = write_synthetic_dataset(tmp_path / "noise", episodes=5, frames_per_episode=30, random_labels=True)
    run = train_model(
        tiny_config(data, tmp_path / "run", lr=3e-3, max_epochs=40, plateau_patience=1, early_stopping_patience=3)
    )
    config = json.loads((run / "config.json").read_text())
    curve = read_loss_curve_csv(run / "loss_curve.csv")
    assert config["stopped_early"] and config["epochs_run"] < 40
    assert config["epochs_run"] == config["best_epoch"] + 3
    assert all(any(np.isclose(r["lr"], 3e-3 * 0.2**k) for k in range(20)) for r in curve)
    assert curve[-1]["lr"] < 3e-3


def test_cosine_schedule_anneals_the_rate_to_zero_by_the_last_step_whatever_validation_does(tiny_config, tmp_path):
    data = write_synthetic_dataset(tmp_path / "noise", episodes=5, frames_per_episode=30, random_labels=True)
    run = train_model(
        tiny_config(data, tmp_path / "run", lr=3e-3, max_epochs=4, lr_schedule="cosine", plateau_patience=0)
    )
    curve = read_loss_curve_csv(run / "loss_curve.csv")
    # the rate each epoch ends with: half a cosine over the 4 epochs' steps, not the plateau's drops
    expected = [3e-3 * 0.5 * (1 + np.cos(np.pi * epoch / 4)) for epoch in (1, 2, 3, 4)]
    assert [r["lr"] for r in curve] == pytest.approx(expected, abs=1e-9)
    with pytest.raises(UserError, match="--lr-schedule"):
        tiny_config(data, tmp_path / "other", lr_schedule="linear").validate()


def _train_args(data, run, tiny_net, *extra) -> list[str]:
    """`fusionnav train` arguments of the tiny net (the settings of the tiny_config fixture)."""
    return [
        "train",
        "--model",
        "netemb",
        "--data",
        str(data),
        "--out",
        str(run),
        "--input-hw",
        "45",
        "80",
        "--model-config",
        json.dumps(tiny_net),
        "--lr",
        "1e-3",
        "--loader-workers",
        "0",
        "--threads",
        "1",
        "--no-progress",
        *extra,
    ]


def test_a_killed_train_command_resumes_after_its_finished_epochs_without_running_them_again(
    tiny_net, toy_data, tmp_path, monkeypatch
):
    run = tmp_path / "run"
    args = _train_args(toy_data, run, tiny_net, "--early-stopping-patience", "200")
    command = "import sys; from fusionnav.cli import main; sys.exit(main())"
    proc = subprocess.Popen([sys.executable, "-c", command, *args, "--epochs", "200"])
    curve_file = run / "loss_curve.csv"
    deadline = time.time() + 120
    while time.time() < deadline and not (curve_file.exists() and len(curve_file.read_text().splitlines()) > 3):
        time.sleep(0.1)
    time.sleep(0.3)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    before = read_loss_curve_csv(curve_file)
    assert len(before) >= 3
    finished = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)["epoch"] + 1
    assert finished in (len(before) - 1, len(before))  # the kill may land between the curve and the checkpoint
    with pytest.raises(UserError, match="has not finished"):
        evaluate_run(run, toy_data, progress=False)
    epochs_started = []
    monkeypatch.setattr(
        ImitationModule, "on_train_epoch_start", lambda module: epochs_started.append(module.current_epoch)
    )
    assert main([*args, "--epochs", str(finished + 2)]) == 0  # a resumed run may train up to another maximum
    assert epochs_started == [finished, finished + 1]  # 0-based: the finished epochs are not run again
    after = read_loss_curve_csv(curve_file)
    assert [r["epoch"] for r in after] == list(range(1, finished + 3))
    assert after[:finished] == before[:finished]


def test_a_rerun_with_other_settings_is_refused_naming_the_setting_but_how_it_runs_may_change(
    tiny_config, trained_run, toy_data
):
    with pytest.raises(UserError, match=r"other settings \(batch_size: 32 -> 16 \(and 1 more\)\).*--overwrite"):
        train_model(tiny_config(toy_data, trained_run, batch_size=16, seed=3))
    with pytest.raises(UserError, match=r"input_hw: \[45, 80\] -> \[30, 80\]"):
        train_model(tiny_config(toy_data, trained_run, input_hw=(30, 80)))
    with pytest.raises(UserError, match=r"lr: 0.001 -> 'auto'"):
        train_model(tiny_config(toy_data, trained_run, lr="auto"))
    how = dict(num_workers=1, threads=2, in_memory="off", accelerator="cpu", progress=True, logger="csv", max_epochs=13)
    assert train_model(tiny_config(toy_data, trained_run, **how)) == trained_run  # finished: skipped


def test_a_run_from_before_lr_requested_was_stored_resumes_with_lr_auto(tiny_config, toy_data, tmp_path):
    run = train_model(tiny_config(toy_data, tmp_path / "run", max_epochs=1))
    config = json.loads((run / "config.json").read_text())
    del config["training"]["lr_requested"]  # what older runs hold: only the number "auto" became
    (run / "config.json").write_text(json.dumps(config))
    assert train_model(tiny_config(toy_data, run, max_epochs=1, lr="auto")) == run  # finished: skipped


def test_overwrite_discards_the_run_and_trains_anew_with_the_new_settings(tiny_config, toy_data, tmp_path):
    run = train_model(tiny_config(toy_data, tmp_path / "run", max_epochs=1))
    train_model(tiny_config(toy_data, run, max_epochs=1, batch_size=16), overwrite=True)
    config = json.loads((run / "config.json").read_text())
    assert config["status"] == "complete" and config["training"]["batch_size"] == 16


def test_a_damaged_checkpoint_or_config_on_resume_is_one_line(tiny_net, toy_data, tmp_path, capsys):
    run = tmp_path / "run"
    args = _train_args(toy_data, run, tiny_net, "--epochs", "2")
    assert main(args) == 0
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, "status": "training"}))  # as if killed in epoch 2
    checkpoint = run / "checkpoints" / "last.ckpt"
    checkpoint.write_bytes(checkpoint.read_bytes()[:1000])
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("fusionnav: error:") and err.count("\n") == 1
    assert "last.ckpt is unreadable" in err and "--overwrite" in err
    (run / "config.json").write_text("[1, 2]")
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("fusionnav: error:") and err.count("\n") == 1 and "config.json" in err
    assert main([*args, "--overwrite"]) == 0
    assert json.loads((run / "config.json").read_text())["status"] == "complete"


def test_a_checkpoint_is_written_beside_last_ckpt_and_renamed_over_it_once_complete(tmp_path, monkeypatch):
    from fusionnav import atomic
    from fusionnav.train.loop import AtomicCheckpointIO

    path = tmp_path / "checkpoints" / "last.ckpt"
    AtomicCheckpointIO().save_checkpoint({"epoch": 0}, path)

    def killed_before_the_rename(source, target):
        assert torch.load(source, weights_only=True) == {"epoch": 1}  # the new checkpoint, whole, beside it
        raise OSError("killed")

    monkeypatch.setattr(atomic.os, "replace", killed_before_the_rename)
    with pytest.raises(OSError, match="killed"):
        AtomicCheckpointIO().save_checkpoint({"epoch": 1}, path)
    assert torch.load(path, weights_only=True) == {"epoch": 0}
    assert sorted(p.name for p in path.parent.iterdir()) == ["last.ckpt"]


def test_rerunning_a_finished_run_skips_it(tiny_config, trained_run, toy_data, caplog):
    stamp = (trained_run / "model.safetensors").stat().st_mtime_ns
    with caplog.at_level(logging.INFO, logger="fusionnav.train"):
        train_model(tiny_config(toy_data, trained_run))
    assert "already finished" in caplog.text
    assert (trained_run / "model.safetensors").stat().st_mtime_ns == stamp


def test_run_directory_of_another_net_is_refused(tiny_config, trained_run, toy_data):
    with pytest.raises(UserError, match="already holds a netemb run"):
        train_model(tiny_config(toy_data, trained_run, model="netgated"))


def test_lr_search_picks_the_lowest_training_loss_and_writes_table_1_row(tiny_config, toy_data, tmp_path):
    config = tiny_config(toy_data, tmp_path, lr_grid=(1e-6, 1e-3), lr_search_epochs=2)
    result = run_lr_search(config, tmp_path / "search")
    assert result.best_lr == min(result.train_loss_by_lr, key=result.train_loss_by_lr.get) == 1e-3
    table = (tmp_path / "search" / "lr_search.md").read_text()
    assert "| netemb |" in table and f"**{result.train_loss_by_lr[1e-3]:.6f}**" in table
    assert (tmp_path / "search" / "lr_search.csv").read_text().splitlines()[1].endswith(",0.001")


def _csv_rows(path):
    with open(path, newline="") as file:
        return list(csv.DictReader(file))


def test_csv_logger_writes_one_row_per_epoch_with_the_losses_and_learning_rate(tiny_config, toy_data, tmp_path):
    run = train_model(tiny_config(toy_data, tmp_path / "run", max_epochs=2, logger="csv"))
    rows = _csv_rows(run / "logs" / "train" / "version_0" / "metrics.csv")
    curve = read_loss_curve_csv(run / "loss_curve.csv")
    assert [int(r["epoch"]) for r in rows] == [int(r["step"]) for r in rows] == [1, 2]
    for row, point in zip(rows, curve):
        for name in ("train_loss", "val_loss", "lr"):
            assert float(row[name]) == pytest.approx(point[name])
    assert not any("gate" in name for name in rows[0])  # NetEmb has no gates


def test_netgated_logs_its_mean_gate_weights_per_epoch(tiny_config, toy_data, tmp_path):
    run = train_model(tiny_config(toy_data, tmp_path / "run", model="netgated", max_epochs=2, logger="csv"))
    rows = _csv_rows(run / "logs" / "train" / "version_0" / "metrics.csv")
    assert len(rows) == 2
    for row in rows:
        for split in ("train", "val"):
            color, depth = float(row[f"{split}_gate_color"]), float(row[f"{split}_gate_depth"])
            assert 0 < color < 1 and color + depth == pytest.approx(1, abs=1e-5)


def test_tensorboard_logger_writes_an_events_file_per_searched_rate(tiny_config, toy_data, tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_lr_search(tiny_config(toy_data, tmp_path, lr_grid=(1e-3,), lr_search_epochs=2, logger="tensorboard"), tmp_path)
    (events,) = (tmp_path / "logs" / "lr_0.001" / "version_0").glob("events.out.tfevents.*")
    scalars = EventAccumulator(str(events)).Reload()
    assert {"train_loss", "lr"} <= set(scalars.Tags()["scalars"])
    assert [e.step for e in scalars.Scalars("train_loss")] == [1, 2]
    assert [e.value for e in scalars.Scalars("lr")] == pytest.approx([1e-3, 1e-3])


def test_train_cli_rejects_nan_labels_with_one_line(tmp_path, capsys):
    data = write_synthetic_dataset(tmp_path / "data", episodes=3, frames_per_episode=4)
    frames = data / "episodes" / "toy-002" / "frames.csv"
    lines = frames.read_text().splitlines()
    lines[2] = lines[2].split(",")[0] + ",nan,0.1"
    frames.write_text("\n".join(lines) + "\n")
    assert main(["train", "--model", "netemb", "--data", str(data), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "toy-002" in err and "NaN" in err


def test_train_cli_rejects_a_missing_dataset(tmp_path, capsys):
    assert main(["train", "--model", "netconemb", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "r")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_mirroring_flips_both_images_and_negates_the_turn(toy_data):
    from fusionnav.data.dataset import FrameDataset
    from fusionnav.data.transforms import InputConfig

    names = sorted(p.name for p in (toy_data / "episodes").iterdir())[:1]
    plain = FrameDataset(toy_data, names, InputConfig((45, 80)))
    mirrored = FrameDataset(toy_data, names, InputConfig((45, 80)), mirror_probability=1.0)
    color, depth, label = plain[3]
    m_color, m_depth, m_label = mirrored[3]
    assert float(m_label) == -float(label) != 0
    assert (m_color == color.flip(-1)).all() and (m_depth == depth.flip(-1)).all()


def test_training_from_memory_twice_with_one_seed_gives_identical_weights(tiny_config, toy_data, tmp_path):
    runs = [
        train_model(
            tiny_config(
                toy_data,
                tmp_path / name,
                max_epochs=2,
                seed=seed,
                in_memory="on",
                mirror_augment=0.5,
                modality_dropout=0.3,
            )
        )
        for name, seed in (("first", 0), ("again", 0), ("other-seed", 1))
    ]
    first, again, other = (load_file(run / "model.safetensors") for run in runs)
    assert first.keys() == again.keys()
    assert all(np.array_equal(first[k], again[k]) for k in first)
    assert any(not np.array_equal(first[k], other[k]) for k in first)
    assert json.loads((runs[0] / "config.json").read_text())["data"]["in_memory"] is True


def test_training_through_a_frame_cache_gives_the_weights_of_training_without_one(tiny_config, toy_data, tmp_path):
    settings = dict(max_epochs=2, in_memory="on", mirror_augment=0.5, modality_dropout=0.3)
    plain = train_model(tiny_config(toy_data, tmp_path / "plain", **settings))
    cache = tmp_path / "cache"
    filled = train_model(tiny_config(toy_data, tmp_path / "filled", frame_cache=str(cache), **settings))
    assert len(list(cache.glob("*.npy"))) == len(list((toy_data / "episodes").iterdir())) - 1  # train + val
    read = train_model(tiny_config(toy_data, tmp_path / "read", frame_cache=str(cache), **settings))
    weights = [load_file(run / "model.safetensors") for run in (plain, filled, read)]
    assert all(np.array_equal(weights[0][k], other[k]) for other in weights[1:] for k in weights[0])


@pytest.mark.parametrize("choice", ["on", "off"])
def test_train_cli_data_in_memory_flag_picks_the_path(tiny_net, toy_data, tmp_path, choice):
    run = tmp_path / choice
    assert (
        main(
            [
                "train",
                "--model",
                "netemb",
                "--data",
                str(toy_data),
                "--out",
                str(run),
                "--input-hw",
                "45",
                "80",
                "--model-config",
                json.dumps(tiny_net),
                "--epochs",
                "1",
                "--loader-workers",
                "0",
                "--threads",
                "1",
                "--no-progress",
                "--data-in-memory",
                choice,
            ]
        )
        == 0
    )
    config = json.loads((run / "config.json").read_text())
    assert config["data"]["in_memory"] is (choice == "on") and config["training"]["in_memory"] == choice


def test_keep_last_keeps_the_final_epochs_weights_and_best_the_lowest_validation_loss(tiny_config, toy_data, tmp_path):
    """The same run twice (same seed, so the same epochs), keeping the best epoch or the last one."""
    runs = {
        keep: train_model(
            tiny_config(
                toy_data, tmp_path / keep, max_epochs=4, in_memory="on", early_stopping_patience=99, keep_weights=keep
            )
        )
        for keep in ("best", "last")
    }
    final = torch.load(runs["last"] / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)["state_dict"]
    final = {k.removeprefix("net."): v.numpy() for k, v in final.items() if k.startswith("net.")}
    kept = {keep: load_file(run / "model.safetensors") for keep, run in runs.items()}
    assert all(np.array_equal(kept["last"][k], final[k]) for k in final)
    config = json.loads((runs["best"] / "config.json").read_text())
    if config["best_epoch"] < config["epochs_run"]:  # the lowest validation loss came before the end
        assert any(not np.array_equal(kept["best"][k], final[k]) for k in final)


def test_an_unknown_keep_choice_is_refused(tiny_config, toy_data, tmp_path):
    with pytest.raises(UserError, match="keep_weights"):
        train_model(tiny_config(toy_data, tmp_path / "run", keep_weights="median"))


def _net_state(state: dict) -> dict:
    return {k.removeprefix("net."): v.numpy() for k, v in state.items() if k.startswith("net.")}


def test_weight_ema_keeps_and_validates_the_average_and_resumes_it(tiny_config, toy_data, tmp_path):
    """With --weight-ema the run keeps the averaged weights (not the final step's), validation measures
    them, and a run resumed after its first epoch ends where an uninterrupted one does."""
    settings = dict(in_memory="on", early_stopping_patience=99, keep_weights="last", weight_ema=0.9)
    whole = train_model(tiny_config(toy_data, tmp_path / "whole", max_epochs=2, **settings))
    checkpoint = torch.load(whole / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    averaged, current = _net_state(checkpoint["state_dict"]), _net_state(checkpoint["current_model_state"])
    kept = load_file(whole / "model.safetensors")
    assert all(np.array_equal(kept[k], averaged[k]) for k in averaged)
    assert any(not np.allclose(kept[k], current[k]) for k in current if kept[k].dtype.kind == "f")

    cut = train_model(tiny_config(toy_data, tmp_path / "resumed", max_epochs=1, **settings))
    stored = json.loads((cut / "config.json").read_text())
    (cut / "config.json").write_text(json.dumps({**stored, "status": "training"}))  # as if killed after epoch 1
    resumed = train_model(tiny_config(toy_data, cut, max_epochs=2, **settings))
    again = load_file(resumed / "model.safetensors")
    assert all(np.allclose(again[k], kept[k], atol=1e-6) for k in kept if kept[k].dtype.kind == "f")
    plain = train_model(tiny_config(toy_data, tmp_path / "plain", max_epochs=2, **{**settings, "weight_ema": 0.0}))
    history = {
        run: json.loads((run / "config.json").read_text())["best_val_loss"] for run in (whole, plain)
    }  # the same steps, validated on other weights
    assert history[whole] != history[plain]


def test_weight_ema_must_lie_in_0_1(tiny_config, toy_data, tmp_path):
    for bad in (-0.1, 1.0):
        with pytest.raises(UserError, match="--weight-ema"):
            tiny_config(toy_data, tmp_path / "run", weight_ema=bad).validate()


def test_keep_epochs_keeps_the_weights_of_the_last_n_epochs(tiny_config, toy_data, tmp_path):
    run = train_model(
        tiny_config(toy_data, tmp_path / "run", max_epochs=4, in_memory="on", keep_weights="last", keep_epochs=2)
    )
    kept = sorted(p.name for p in (run / "epochs").iterdir())
    assert kept == ["epoch-03.safetensors", "epoch-04.safetensors"]
    final, last_epoch = load_file(run / "model.safetensors"), load_file(run / "epochs" / "epoch-04.safetensors")
    assert all(np.array_equal(final[k], last_epoch[k]) for k in final)
    third = load_file(run / "epochs" / "epoch-03.safetensors")
    assert any(not np.array_equal(third[k], final[k]) for k in final)
    assert not (train_model(tiny_config(toy_data, tmp_path / "plain", max_epochs=1)) / "epochs").exists()
