"""Turn classes: a net whose output layer chooses one of a few turn rates (train --turn-classes)."""

import json
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from fusionnav.cli import main
from fusionnav.errors import UserError
from fusionnav.evaluate.metrics import evaluate_run
from fusionnav.models.build import build_model, make_config
from fusionnav.policy import load_policy
from fusionnav.train.config import parse_turn_classes
from fusionnav.train.loop import ImitationModule, net_overrides
from fusionnav.train.trainer import train_model

RATES = (-0.3, -0.15, 0.0, 0.15, 0.3)


@pytest.fixture(scope="module")
def classes_run(tiny_config, toy_data, tmp_path_factory):
    return train_model(tiny_config(toy_data, tmp_path_factory.mktemp("classes") / "run", turn_classes=RATES))


@pytest.mark.parametrize("name", ["netemb", "netconemb", "netgated"])
def test_every_net_outputs_one_logit_per_rate_and_drives_the_most_likely(name, tiny_net):
    net = build_model(make_config(name, input_hw=(45, 80), turn_classes_radps=RATES, **tiny_net)).eval()
    color, depth = torch.rand(3, 3, 45, 80), torch.rand(3, 1, 45, 80)
    logits = net.outputs(color, depth)
    assert logits.shape == (3, len(RATES))
    assert torch.equal(net(color, depth), torch.tensor(RATES)[logits.argmax(dim=1)])


def test_labels_go_to_the_nearest_rate_and_the_loss_is_its_cross_entropy(tiny_net):
    net = build_model(make_config("netemb", input_hw=(45, 80), turn_classes_radps=RATES, **tiny_net))
    assert net.turn_class_of(torch.tensor([-0.5, -0.2, -0.05, 0.08, 0.3, 0.9])).tolist() == [0, 1, 2, 3, 4, 4]
    module = ImitationModule(net, lr=1e-3)
    batch = (torch.rand(4, 3, 45, 80), torch.rand(4, 1, 45, 80), torch.tensor([0.3, 0.0, -0.15, 0.15]))
    logits = net.outputs(*batch[:2])
    expected = torch.nn.functional.cross_entropy(logits, torch.tensor([4, 2, 1, 3]))
    assert torch.allclose(module._losses(batch)[0], expected)


def test_soft_turn_labels_weigh_each_rate_by_a_gaussian_of_its_distance_from_the_label(tiny_net):
    net = build_model(make_config("netemb", input_hw=(45, 80), turn_classes_radps=RATES, **tiny_net))
    batch = (torch.rand(2, 3, 45, 80), torch.rand(2, 1, 45, 80), torch.tensor([0.15, -0.3]))
    log_p = torch.log_softmax(net.outputs(*batch[:2]), dim=1)
    weights = torch.exp(-0.5 * ((torch.tensor(RATES)[None] - batch[2][:, None]) / 0.1) ** 2)
    expected = -(weights / weights.sum(1, keepdim=True) * log_p).sum(1).mean()
    soft = ImitationModule(net, lr=1e-3, turn_label_sigma_radps=0.1)._losses(batch)[0]
    assert torch.allclose(soft, expected)
    assert not torch.allclose(soft, ImitationModule(net, lr=1e-3)._losses(batch)[0])
    narrow = ImitationModule(net, lr=1e-3, turn_label_sigma_radps=1e-3)._losses(batch)[0]  # the hard target
    assert torch.allclose(narrow, ImitationModule(net, lr=1e-3)._losses(batch)[0])


def test_a_trained_classes_run_commands_only_its_rates_and_learns_the_turn(classes_run, toy_data):
    config = json.loads((classes_run / "config.json").read_text())
    assert config["model"]["turn_classes_radps"] == list(RATES)
    metrics = evaluate_run(classes_run, toy_data, progress=False)
    assert metrics["mae_radps"] < 0.1  # labels span about ±0.35 rad/s; the nearest rate is within 0.075
    policy = load_policy(classes_run)
    rng = np.random.default_rng(0)
    commands = {
        round(
            policy(
                rng.integers(0, 255, (90, 160, 3), dtype=np.uint8), rng.integers(0, 4000, (90, 160), dtype=np.uint16)
            ),
            6,
        )
        for _ in range(5)
    }
    assert commands <= set(RATES)


def test_a_classes_run_exports_to_onnx_with_parity(classes_run, tmp_path):
    pytest.importorskip("onnxruntime")
    from fusionnav.export.onnx_export import export_onnx

    report = export_onnx(classes_run, tmp_path / "classes.onnx", quantize=False)
    assert report.max_abs_error_radps == 0.0  # the same rate chosen on every frame


def test_turn_classes_from_data_are_the_distinct_labels_and_their_mirror_images(tiny_config):
    labels = np.array([0.0, 0.15, 0.15, 0.5, -0.15, 0.0], dtype=np.float32)
    train_set = SimpleNamespace(angular_velocity_radps=labels)
    config = tiny_config("d", "o", turn_classes="data", mirror_augment=0.5)
    assert net_overrides(config, train_set)["turn_classes_radps"] == [-0.5, -0.15, 0.0, 0.15, 0.5]
    unmirrored = tiny_config("d", "o", turn_classes="data")
    assert net_overrides(unmirrored, train_set)["turn_classes_radps"] == [-0.15, 0.0, 0.15, 0.5]


def test_turn_classes_from_continuous_labels_are_refused_naming_the_way_out(tiny_config):
    train_set = SimpleNamespace(angular_velocity_radps=np.linspace(-0.4, 0.4, 500, dtype=np.float32))
    with pytest.raises(UserError, match=r"500 distinct .* \(--turn-classes none\)"):
        net_overrides(tiny_config("d", "o", turn_classes="data"), train_set)


@pytest.mark.parametrize(
    "value, message",
    [
        ("0.5,0", "at least two increasing rates"),
        ("0.1", "at least two increasing rates"),
        ("0,nan", "finite number"),
        ("left,right", "expected none, data or comma-separated rates"),
    ],
)
def test_bad_turn_classes_are_one_line_and_exit_2(value, message, toy_data, tmp_path, capsys):
    argv = [
        "train",
        "--model",
        "netemb",
        "--data",
        str(toy_data),
        "--out",
        str(tmp_path / "r"),
        "--turn-classes",
        value,
    ]
    try:
        code = main(argv)
    except SystemExit as stop:  # argparse's own refusals
        code = stop.code
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and message in err, err
    assert not (tmp_path / "r").exists()


def test_parse_turn_classes_reads_none_data_and_rates():
    assert parse_turn_classes("none") == ()
    assert parse_turn_classes("data") == "data"
    assert parse_turn_classes("-0.5,0,0.5") == (-0.5, 0.0, 0.5)


def test_saliency_of_a_classes_net_follows_the_chosen_rates_logit(classes_run):
    from fusionnav.evaluate.saliency import attributions

    policy = load_policy(classes_run)
    rng = np.random.default_rng(1)
    color = rng.integers(0, 255, (90, 160, 3), dtype=np.uint8)
    depth = rng.integers(300, 4000, (90, 160), dtype=np.uint16)
    color_map, depth_map, predicted, _ = attributions(policy, color, depth, 0.001)
    assert round(predicted, 6) in RATES and predicted == pytest.approx(policy(color, depth))
    assert color_map.sum() > 0 and depth_map.sum() > 0  # an argmax alone would give no gradient
