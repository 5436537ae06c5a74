"""Closed-loop trials drive a run's net on ONNX Runtime, on an export made once and redone only when
the run's weights change; on torch when asked; and either way trials.json says which drove."""

import json
import shutil

import pytest

from fusionnav.cli import main
from fusionnav.sim.camera import CameraParams
from fusionnav.sim.trials import run_trials

pytest.importorskip("onnxruntime", reason="needs onnxruntime (pip install 'fusionnav[runtime]')")
pytest.importorskip("torch")

FRAMES_HW = (45, 80)  # toy_data's frames: the export takes them raw
CAMERA = CameraParams(width=FRAMES_HW[1], height=FRAMES_HW[0])
SHORT = {"length_m": "5"}


@pytest.fixture(scope="module")
def exported_run(tiny_run, tmp_path_factory):
    """A copy of the tiny run (its exports stay out of the shared one), exported once for trials at FRAMES_HW."""
    from fusionnav.export.trial_policy import trial_export

    run = shutil.copytree(tiny_run, tmp_path_factory.mktemp("trial_backend") / "run")
    trial_export(run, FRAMES_HW)
    return run


@pytest.fixture
def run(exported_run, tmp_path):
    return shutil.copytree(exported_run, tmp_path / "run")


@pytest.fixture
def one_torch_thread():
    """As a trial worker runs: a second thread on a shared 2-core machine slows batch-1 torch down many times over."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_onnx_and_torch_trials_end_alike_and_record_their_backend(exported_run, one_torch_thread):
    from fusionnav.export.trial_policy import trial_policy_maker

    summaries = {
        backend: run_trials(
            trial_policy_maker(exported_run, FRAMES_HW, backend=backend)(),
            "known",
            2,
            world=SHORT,
            camera=CAMERA,
            progress=False,
        )
        for backend in ("onnx", "torch")
    }
    onnx, torch = summaries["onnx"], summaries["torch"]
    assert [(r.seed, r.outcome, r.failure) for r in onnx.results] == [
        (r.seed, r.outcome, r.failure) for r in torch.results
    ]
    assert all(abs(a.progress - b.progress) <= 0.1 for a, b in zip(onnx.results, torch.results))
    assert onnx.backend["name"] == "onnx" and onnx.backend["threads"] == 1 and onnx.backend["raw_frames"]
    assert onnx.backend["file"] == str(exported_run / "onnx" / "trials-45x80.onnx")
    assert torch.backend["name"] == "torch"
    assert onnx.to_json()["backend"] == onnx.backend


def test_trials_reuse_a_current_export_and_export_again_for_new_weights(run, monkeypatch):
    import fusionnav.export.onnx_export as onnx_export
    from fusionnav.export.trial_policy import trial_export
    from fusionnav.train.checkpoint import WEIGHTS_FILE, load_run, save_weights

    exports = []
    monkeypatch.setattr(onnx_export, "export_onnx", lambda *args, **kwargs: exports.append((args, kwargs)))
    cached = run / "onnx" / "trials-45x80.onnx"
    assert trial_export(run, FRAMES_HW) == cached and not exports
    shutil.copy(cached, run / "model.onnx")  # as 'fusionnav export RUN' would write it: current, so trials take it
    assert trial_export(run, FRAMES_HW) == run / "model.onnx" and not exports
    model, _, _ = load_run(run)
    for parameter in model.parameters():
        parameter.data.mul_(1.01)
    save_weights(model, run / WEIGHTS_FILE)
    with pytest.raises(AttributeError):  # the stub returns no report: it was asked to export
        trial_export(run, FRAMES_HW)
    assert exports == [((run, cached), {"camera_hw": FRAMES_HW})]


def test_navigate_drives_on_onnx_by_default_and_on_torch_when_asked(run, tmp_path, capsys, one_torch_thread):
    for backend in ("auto", "torch"):
        out = tmp_path / backend
        argv = ["navigate", str(run), "--trials", "1", "--out", str(out), "--no-progress", "--backend", backend]
        assert main([*argv, "--world-param", "length_m=5"]) == 0
        recorded = json.loads((out / "trials.json").read_text())["backend"]
        assert recorded["name"] == ("onnx" if backend == "auto" else "torch")
        assert f"policy on {recorded['name']}" in capsys.readouterr().out


def test_auto_falls_back_to_torch_with_a_warning_when_the_run_cannot_be_exported(run, caplog):
    from fusionnav.errors import UserError
    from fusionnav.export.trial_policy import trial_policy_maker

    shutil.rmtree(run / "onnx")
    config = json.loads((run / "config.json").read_text())
    config["data"]["root"] = str(run / "no-such-dataset")  # the export's parity check has no frames
    (run / "config.json").write_text(json.dumps(config))
    assert trial_policy_maker(run, FRAMES_HW)().backend["name"] == "torch"
    assert "trials run on torch" in caplog.text and "no-such-dataset" in caplog.text
    with pytest.raises(UserError, match="no-such-dataset"):
        trial_policy_maker(run, FRAMES_HW, backend="onnx")
