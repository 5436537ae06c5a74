"""Training runs side by side, each in its own process, give the runs that one after the other give."""

import json
from dataclasses import replace

import pytest
from safetensors.numpy import load_file

from fusionnav.errors import UserError
from fusionnav.parallel import run_side_by_side
from fusionnav.train.lr_search import run_lr_search
from fusionnav.train.trainer import train_model


def test_side_by_side_training_gives_the_same_runs_as_sequential(tiny_config, toy_data, tmp_path):
    # streamed, with a loader process per run as for data larger than RAM: the runs' processes must be allowed children
    configs = [
        tiny_config(
            toy_data,
            tmp_path / f"one-by-one-{seed}",
            max_epochs=2,
            seed=seed,
            mirror_augment=0.5,
            num_workers=1,
            in_memory="off",
        )
        for seed in (0, 1)
    ]
    for config in configs:
        train_model(config)
    side_by_side = [replace(c, out_dir=str(tmp_path / f"side-by-side-{c.seed}")) for c in configs]
    finished = {config.seed: run for config, run in run_side_by_side(train_model, side_by_side, 2)}
    assert sorted(finished) == [0, 1]
    for config in configs:
        alone, beside = tmp_path / f"one-by-one-{config.seed}", finished[config.seed]
        assert (
            json.loads((alone / "config.json").read_text())["best_val_loss"]
            == json.loads((beside / "config.json").read_text())["best_val_loss"]
        )
        weights_alone, weights_beside = load_file(alone / "model.safetensors"), load_file(beside / "model.safetensors")
        assert weights_alone.keys() == weights_beside.keys()
        assert all((weights_alone[k] == weights_beside[k]).all() for k in weights_alone)
    seed_0, seed_1 = (load_file(tmp_path / f"one-by-one-{s}" / "model.safetensors") for s in (0, 1))
    assert any((seed_0[k] != seed_1[k]).any() for k in seed_0)  # the comparison can tell runs apart


def test_grid_search_side_by_side_gives_the_same_losses(tiny_config, toy_data, tmp_path):
    config = tiny_config(toy_data, tmp_path / "unused", lr_grid=(1e-4, 1e-3, 3e-3), lr_search_epochs=1)
    one_by_one = run_lr_search(config, tmp_path / "one-by-one", processes=1)
    side_by_side = run_lr_search(config, tmp_path / "side-by-side", processes=2)
    assert side_by_side.train_loss_by_lr == one_by_one.train_loss_by_lr
    assert side_by_side.best_lr == one_by_one.best_lr
    assert len(set(one_by_one.train_loss_by_lr.values())) == 3


def test_a_failing_run_side_by_side_raises_its_error_here(tiny_config, toy_data, tmp_path):
    good = tiny_config(toy_data, tmp_path / "good", max_epochs=1)
    bad = tiny_config(tmp_path / "no-such-data", tmp_path / "bad", max_epochs=1)
    with pytest.raises(UserError, match="no-such-data"):
        list(run_side_by_side(train_model, [good, bad], 2))
