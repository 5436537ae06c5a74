"""Training keeps the memory a step frees for the next one (fusionnav.train.allocator): after warm-up, a
training step of the quick NetEmb faults in almost no fresh pages (about 2,500 a step without it). With the
thresholds raised an odd step still faults in one block (about 1,800 pages), so the kept path is judged
by its median step; glibc as it comes faults unevenly, 0-9,000 pages a step, so it is judged by its mean."""

import subprocess
import sys

import pytest

STEPS = """
import resource, statistics, sys, torch
from fusionnav.models import build_model, make_config
from fusionnav.train.allocator import keep_freed_memory
if sys.argv[1] == "kept":
    assert keep_freed_memory() and keep_freed_memory()  # (a second call changes nothing)
torch.set_num_threads(1)
net = build_model(make_config("netemb", input_hw=(45, 80), trunk_channels=[8, 16, 32, 32], embed_dim=128)).train()
optimizer = torch.optim.Adam(net.parameters())
color, depth, target = torch.rand(64, 3, 45, 80), torch.rand(64, 1, 45, 80), torch.rand(64)
faults = []
for k in range(25):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    loss = torch.nn.functional.mse_loss(net(color, depth).squeeze(-1), target)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
print(statistics.mean(faults[5:]), statistics.median(faults[5:]))  # after 5 warm-up steps
"""


def _faults_per_step(mode: str) -> tuple[float, float]:
    """(mean, median) page faults per training step."""
    out = subprocess.run([sys.executable, "-c", STEPS, mode], check=True, capture_output=True, text=True).stdout
    mean, median = map(float, out.split())
    return mean, median


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the allocator thresholds are glibc's (Linux)")
def test_a_training_step_reuses_the_memory_the_last_one_freed():
    (as_is, _), (_, kept) = _faults_per_step("as-is"), _faults_per_step("kept")
    assert as_is > 500  # glibc maps fresh pages for the step's large blocks again and again
    assert kept < as_is / 10
