"""`RunConfig`: the one reader and writer of a run's config.json, which old runs' files still satisfy."""

import json
from pathlib import Path

import pytest

from fusionnav.data.inputs import InputConfig
from fusionnav.errors import UserError
from fusionnav.train.run_config import RunConfig

OLD = Path(__file__).parent / "data" / "old_run_config.json"  # written before RunConfig, input_hw in three places


def test_an_old_runs_config_reads_with_its_input_size_in_one_place(tmp_path):
    raw = json.loads(OLD.read_text())
    assert raw["model"]["input_hw"] == raw["input"]["input_hw"] == raw["training"]["input_hw"] == [45, 80]
    config = RunConfig.from_json(raw)
    assert config.input == InputConfig((45, 80), 6.0, "depth") and config.model_name == "netemb"
    assert config.complete and config.best_epoch == 1 and config.lr == 0.001
    assert config.data.episodes("test") == ["toy-002"] and config.data.frames == {"train": 10, "val": 10}
    assert config.model_json()["input_hw"] == [45, 80]
    written = json.loads(json.dumps(config.to_json()))  # as it lands on disk
    assert "input_hw" not in written["model"] and "input_hw" not in written["training"]
    assert written["input"]["input_hw"] == [45, 80]
    # everything else of the old file is kept, in the same order
    expected = {k: v for k, v in raw.items()}
    expected["model"] = {k: v for k, v in raw["model"].items() if k != "input_hw"}
    # the defaults of runs from before the fields
    expected["input"] = {**raw["input"], "depth_resize": "nearest", "floor_cut_m": []}
    expected["training"] = {
        k: v for k, v in raw["training"].items() if k not in ("input_hw", "max_depth_m", "depth_encoding")
    }
    assert list(written) == list(expected) and written == expected


def test_a_config_survives_a_write_and_a_read(tmp_path):
    config = RunConfig.from_json(json.loads(OLD.read_text()))
    config.write(tmp_path)
    assert RunConfig.read(tmp_path) == config
    assert not list(tmp_path.glob("*.tmp"))


def test_a_missing_or_broken_config_is_one_line_that_says_what_to_do(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        RunConfig.read(tmp_path / "nowhere")
    with pytest.raises(UserError, match="no config.json"):
        RunConfig.read(tmp_path)
    (tmp_path / "config.json").write_text("{")
    with pytest.raises(UserError, match="not valid JSON"):
        RunConfig.read(tmp_path)
    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(UserError, match="not a fusionnav run config"):
        RunConfig.read(tmp_path)
