import json
import shutil

import numpy as np
import pytest

from fusionnav.cli import main
from fusionnav.data.dataset import FrameDataset
from fusionnav.evaluate.ablation import run_ablation
from fusionnav.evaluate.metrics import predict_split, regression_metrics
from fusionnav.policy import load_policy
from fusionnav.train.trainer import train_model


@pytest.fixture(scope="module")
def gated_run(tiny_config, toy_data, tmp_path_factory):
    return train_model(tiny_config(toy_data, tmp_path_factory.mktemp("runs") / "gated", model="netgated", max_epochs=4))


def test_metrics_match_hand_computed_values():
    metrics = regression_metrics(np.array([0.0, 0.1, -0.2, 0.3]), np.array([0.0, 0.2, -0.2, 0.1]))
    assert metrics["mae_radps"] == pytest.approx(0.075)
    assert metrics["rmse_radps"] == pytest.approx(np.sqrt((0.01 + 0.04) / 4))
    assert metrics["medae_radps"] == pytest.approx(0.05)
    true, pred = np.array([0.0, 0.1, -0.2, 0.3]), np.array([0.0, 0.2, -0.2, 0.1])
    assert metrics["variance_score"] == pytest.approx(1 - np.var(true - pred) / np.var(true))


def test_policy_on_raw_frames_equals_the_evaluation_path(gated_run, toy_data):
    policy = load_policy(gated_run)
    config = policy.run_config
    dataset = FrameDataset(toy_data, config.data.episodes("test"), policy.input_config)
    batched = predict_split(policy, dataset, batch_size=16, progress=False)
    for index in (0, 7, len(dataset) - 1):
        color, depth, scale = dataset.raw_frame(index)
        assert policy(color, depth, scale) == pytest.approx(float(batched[index]), abs=1e-5)


def test_policy_with_a_failed_sensor_differs_from_fused(gated_run, toy_data):
    fused, depth_only = load_policy(gated_run), load_policy(gated_run, modality="depth")
    dataset = FrameDataset(toy_data, fused.run_config.data.episodes("test"), fused.input_config)
    color, depth, scale = dataset.raw_frame(0)
    assert fused(color, depth, scale) != depth_only(color, depth, scale)
    assert depth_only(color, depth, scale) == depth_only(np.zeros_like(color), depth, scale)


def test_evaluate_cli_writes_table_2_json_and_markdown(gated_run, toy_data, tmp_path, capsys):
    assert main(["evaluate", str(gated_run), "--data", str(toy_data), "--out", str(tmp_path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    metrics = json.loads((gated_run / "metrics.json").read_text())
    assert "| NetGated |" in out and f"{1e3 * metrics['mae_radps']:.2f}" in out
    assert json.loads((tmp_path / "table2.json").read_text())["rows"][0]["model"] == "netgated"
    assert "MedAE ×10³" in (gated_run / "metrics.md").read_text()


def test_evaluate_without_data_uses_the_dataset_the_run_was_trained_on(gated_run, toy_data, capsys):
    assert main(["evaluate", str(gated_run), "--data", str(toy_data), "--no-progress"]) == 0
    with_data = json.loads((gated_run / "metrics.json").read_text())
    assert main(["evaluate", str(gated_run), "--no-progress"]) == 0
    assert json.loads((gated_run / "metrics.json").read_text()) == with_data


def test_evaluate_without_data_whose_run_dataset_is_gone_says_pass_data(gated_run, tmp_path, capsys):
    moved = shutil.copytree(gated_run, tmp_path / "run")
    config = json.loads((moved / "config.json").read_text())
    config["data"]["root"] = str(tmp_path / "gone")
    (moved / "config.json").write_text(json.dumps(config))
    assert main(["evaluate", str(moved), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"({tmp_path / 'gone'})" in err and "pass --data DATA" in err and err.count("\n") == 1


def test_evaluate_on_a_dataset_without_the_runs_episodes_fails_clearly(gated_run, tmp_path, capsys):
    from fusionnav.data.synthetic import write_synthetic_dataset

    other = write_synthetic_dataset(tmp_path / "other", episodes=3, frames_per_episode=3)
    for episode in (other / "episodes").iterdir():
        episode.rename(episode.with_name("x" + episode.name))
    assert main(["evaluate", str(gated_run), "--data", str(other), "--no-progress"]) == 2
    assert "is this the dataset the run was trained on" in capsys.readouterr().err


def test_ablation_trains_one_run_per_modality_and_writes_table_3(tiny_config, toy_data, tmp_path):
    rows = run_ablation(tiny_config(toy_data, "", max_epochs=3), ["netemb"], tmp_path)
    assert [(r["model"], r["trained_modality"]) for r in rows] == [("netemb", "color"), ("netemb", "depth")]
    table = (tmp_path / "table3.md").read_text()
    assert "Color Images" in table and "Depth Images" in table
    assert json.loads((tmp_path / "netemb-depth" / "config.json").read_text())["modality"] == "depth"
