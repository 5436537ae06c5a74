"""`fusionnav saliency`: per-modality |gradient x input| maps and color shares of a trained run."""

import json

import numpy as np
import pytest
import torch

from fusionnav.cli import main
from fusionnav.evaluate.saliency import attributions, pick_frames
from fusionnav.policy.torch_policy import TorchPolicy
from fusionnav.train.trainer import train_model


@pytest.fixture(scope="module")
def gated_run(tiny_config, toy_data, tmp_path_factory):
    return train_model(
        tiny_config(toy_data, tmp_path_factory.mktemp("saliency") / "gated", model="netgated", max_epochs=2)
    )


def test_saliency_writes_the_figure_and_each_frames_color_share(gated_run, tmp_path, capsys):
    assert main(["saliency", str(gated_run), "--out", str(tmp_path / "s"), "--frames", "3"]) == 0
    summary = json.loads((tmp_path / "s" / "saliency.json").read_text())
    assert (tmp_path / "s" / "saliency.png").stat().st_size > 10_000
    assert len(summary["frames"]) == 3 and summary["model"] == "netgated"
    test_episodes = set(json.loads((gated_run / "config.json").read_text())["data"]["split"]["test"])
    assert {f["episode"] for f in summary["frames"]} <= test_episodes
    for frame in summary["frames"]:
        assert 0 < frame["color_share"] < 1 and 0 < frame["gate_color"] < 1
    assert summary["mean_color_share"] == pytest.approx(np.mean([f["color_share"] for f in summary["frames"]]))
    assert "of the attribution; the gate weighs color" in capsys.readouterr().out


def test_a_net_blind_to_one_input_gets_no_attribution_there(gated_run):
    policy = TorchPolicy.from_run(gated_run)
    _, _, color, depth, scale, _ = pick_frames(policy, None, 1)[0]
    color_map, depth_map, predicted, _ = attributions(policy, color, depth, scale)
    assert color_map.sum() > 0 and depth_map.sum() > 0
    assert predicted == pytest.approx(policy(color, depth, scale), abs=1e-6)  # the same prediction as the policy's
    with torch.no_grad():
        policy.model.depth_trunk.layers[0].weight.zero_()  # the depth trunk's first convolution sees nothing
    _, depth_map, _, _ = attributions(policy, color, depth, scale)
    assert depth_map.sum() == 0
    masked = TorchPolicy.from_run(gated_run, "depth")  # color zeroed at run time: a dead color camera
    color_map, depth_map, _, _ = attributions(masked, color, depth, scale)
    assert color_map.sum() == 0 and depth_map.sum() > 0


def test_saliency_bad_input_is_one_line(gated_run, tmp_path, capsys):
    assert main(["saliency", str(gated_run), "--out", str(tmp_path / "s"), "--frames", "0"]) == 2
    assert main(["saliency", str(gated_run), "--out", str(tmp_path / "s"), "--data", str(tmp_path / "nowhere")]) == 2
    assert main(["saliency", str(tmp_path / "no-run"), "--out", str(tmp_path / "s")]) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("fusionnav: error:")]
    assert len(errors) == 3
