"""An exported `.onnx` policy runs without torch: `drive`, `navigate` and the ROS node's code path
import none of it, and `drive` works in a virtual environment where torch is not even installed
(`.venv-notorch`, which `.ci/run` makes with `pip install -e '.[runtime]'`)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fusionnav.robot.base_emulator import EmulatedBase

pytest.importorskip("onnxruntime", reason="needs onnxruntime (pip install 'fusionnav[runtime]')")

REPO = Path(__file__).resolve().parents[1]
NO_TORCH_PYTHON = REPO / ".venv-notorch" / "bin" / "python"
HEAVY = ("torch", "lightning", "safetensors", "sklearn")

# Runs `fusionnav ARGS` in this process, then prints which heavy modules it imported.
RUN_AND_LIST_MODULES = (
    "import json, sys\n"
    "from fusionnav.cli import main\n"
    "rc = main(sys.argv[1:])\n"
    f"heavy = sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r})\n"
    "print('MODULES ' + json.dumps({'rc': rc, 'heavy': heavy}))\n"
)


@pytest.fixture(scope="module")
def exported(tiny_config, tmp_path_factory):
    """(a dataset of 45x80 frames, the .onnx file of a net trained on it for one epoch)."""
    from fusionnav.data.synthetic import write_synthetic_dataset
    from fusionnav.export.onnx_export import export_onnx
    from fusionnav.train.trainer import train_model

    root = tmp_path_factory.mktemp("torch_free")
    data = write_synthetic_dataset(root / "data", episodes=3, frames_per_episode=10)
    run = train_model(tiny_config(data, root / "run", max_epochs=1))
    return data, export_onnx(run, root / "model.onnx", data_dir=data, quantize=False).path


def run_and_list_modules(python, *args: str, timeout_s: float = 120) -> tuple[dict, subprocess.CompletedProcess]:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    result = subprocess.run(
        [str(python), "-c", RUN_AND_LIST_MODULES, *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        cwd=REPO,
        env=env,
    )
    line = next((line for line in result.stdout.splitlines() if line.startswith("MODULES ")), None)
    assert line is not None, f"the command did not finish: {result.stderr[-2000:]}"
    return json.loads(line[len("MODULES ") :]), result


def wheel_lines(base: EmulatedBase) -> list[str]:
    return [line for _, line in base.received if line.startswith("V ")]


def test_driving_an_onnx_file_imports_no_torch(exported):
    data, onnx_file = exported
    with EmulatedBase() as base:
        found, result = run_and_list_modules(
            sys.executable,
            "drive",
            str(onnx_file),
            "--replay",
            str(data),
            "--port",
            base.port,
            "--rate",
            "10",
            "--duration",
            "1.5",
        )
        assert found == {"rc": 0, "heavy": []}, result.stderr[-2000:]
        assert wheel_lines(base) and base.received[-1][1].startswith("S ")


def test_navigating_with_an_onnx_file_imports_no_torch(exported, tmp_path):
    pytest.importorskip("mujoco", reason="navigate needs the simulator (pip install 'fusionnav[sim]')")
    _, onnx_file = exported
    found, result = run_and_list_modules(
        sys.executable,
        "navigate",
        str(onnx_file),
        "--family",
        "known",
        "--trials",
        "1",
        "--camera-hw",
        "45",
        "80",
        "--world-param",
        "length_m=4",
        "--plot-trials",
        "0",
        "--no-progress",
        "--out",
        str(tmp_path),
        timeout_s=300,
    )
    assert found == {"rc": 0, "heavy": []}, result.stderr[-2000:]
    assert len(json.loads((tmp_path / "trials.json").read_text())["results"]) == 1


def test_the_ros_nodes_code_path_with_an_onnx_file_imports_no_torch(exported):
    """Without a ROS master here: the node's modules, its loop parts and the policy it loads."""
    data, onnx_file = exported
    script = (
        "import sys\n"
        "import numpy as np\n"
        "from fusionnav.cli import build_parser\n"
        "from fusionnav.data.episodes import list_episodes\n"
        "from fusionnav.policy import load_policy, parse_onnx_providers\n"
        "from fusionnav.ros import node as ros_node\n"
        "from fusionnav.robot.loop import ControlLoop, loop_parts_from\n"
        f"args = build_parser().parse_args(['ros', 'node', {str(onnx_file)!r}])\n"
        "settings = ros_node.NodeSettings.resolve(vars(args), lambda name, default: default)\n"
        "config, drive = loop_parts_from(settings)\n"
        "policy = load_policy(args.run, None, parse_onnx_providers(settings.onnx_providers))\n"
        f"episode = list_episodes({str(data)!r})[0]\n"
        "command = ControlLoop(None, policy, None, drive, config).command_for(\n"
        "    policy(np.array(episode.color[0]), np.array(episode.depth[0]), episode.meta.depth_scale_m))\n"
        "assert np.isfinite(command.left_wheel_radps)\n"
        f"print(sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r}))\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip() == "[]"


@pytest.mark.skipif(
    not NO_TORCH_PYTHON.exists(),
    reason=".venv-notorch does not exist (.ci/run makes it: python3 -m venv .venv-notorch && "
    ".venv-notorch/bin/pip install -e '.[runtime]')",
)
def test_drive_runs_an_onnx_file_where_torch_is_not_installed(exported):
    data, onnx_file = exported
    probe = subprocess.run(
        [
            str(NO_TORCH_PYTHON),
            "-c",
            "import fusionnav, importlib.util as u; print(fusionnav.__file__, u.find_spec('torch') is None)",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert probe.returncode == 0, probe.stderr
    where, no_torch = probe.stdout.split()
    assert Path(where).resolve().is_relative_to(REPO / "src") and no_torch == "True"  # this checkout, no torch
    with EmulatedBase() as base:
        found, result = run_and_list_modules(
            NO_TORCH_PYTHON,
            "drive",
            str(onnx_file),
            "--replay",
            str(data),
            "--port",
            base.port,
            "--rate",
            "10",
            "--duration",
            "1.5",
            "--stats",
        )
        assert found == {"rc": 0, "heavy": []}, result.stderr[-2000:]
        assert "policy commands" in result.stdout and "latency p50" in result.stdout
        sent = wheel_lines(base)
        assert len(sent) >= 2 and base.received[-1][1].startswith("S ") and base.wheel_radps == (0.0, 0.0)


def test_a_command_that_needs_torch_names_the_extra_to_install_where_torch_is_missing():
    script = (
        "import sys; sys.modules['torch'] = None  # as if torch were not installed\n"
        "from fusionnav.cli import main; sys.exit(main(sys.argv[1:]))"
    )
    result = subprocess.run([sys.executable, "-c", script, "models"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "fusionnav: error: 'models' needs torch, which is not installed; pip install 'fusionnav[train]'"
    ]
