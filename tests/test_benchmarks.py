"""The benchmark and study scripts still run against the package they measure (they are too slow for
the suite in full): every script's --help in benchmarks/ and scripts/, and bench_train's Lightning step
on a toy net."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from fusionnav.models import make_config

ROOT = Path(__file__).resolve().parent.parent
BENCHMARKS = ROOT / "benchmarks"


@pytest.mark.parametrize(
    "script",
    sorted(str(p.relative_to(ROOT)) for folder in ("benchmarks", "scripts") for p in (ROOT / folder).glob("*.py")),
)
def test_every_benchmark_and_study_script_starts_and_explains_itself(script):
    done = subprocess.run([sys.executable, str(ROOT / script), "--help"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "usage:" in done.stdout


def test_bench_train_times_a_lightning_step_from_memory(tmp_path):
    spec = importlib.util.spec_from_file_location("bench_train", BENCHMARKS / "bench_train.py")
    bench_train = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench_train)
    toy = make_config("netemb", input_hw=(36, 64), trunk_channels=(4, 8, 8, 8), embed_dim=16, head_dims=(8, 4))
    assert bench_train.lightning_memory_samples_per_s(toy, 8, 3, 1, tmp_path) > 0
