"""Training keeps the memory a step frees for the next one (fusionnav.train.allocator): after warm-up, a
training step of the quick NetEmb faults in almost no fresh pages (about 2,500 a step without it)."""

import subprocess
import sys

import pytest

STEPS = """
import resource, sys, torch
from fusionnav.models import build_model, make_config
from fusionnav.train.allocator import keep_freed_memory
if sys.argv[1] == "kept":
    assert keep_freed_memory() and keep_freed_memory()  # (a second call changes nothing)
torch.set_num_threads(1)
net = build_model(make_config("netemb", input_hw=(45, 80), trunk_channels=[8, 16, 32, 32], embed_dim=128)).train()
optimizer = torch.optim.Adam(net.parameters())
color, depth, target = torch.rand(64, 3, 45, 80), torch.rand(64, 1, 45, 80), torch.rand(64)
for k in range(15):
    if k == 5:
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    loss = torch.nn.functional.mse_loss(net(color, depth).squeeze(-1), target)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 10)
"""


def _faults_per_step(mode: str) -> float:
    return float(subprocess.run([sys.executable, "-c", STEPS, mode], check=True, capture_output=True, text=True).stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the allocator thresholds are glibc's (Linux)")
def test_a_training_step_reuses_the_memory_the_last_one_freed():
    as_is, kept = _faults_per_step("as-is"), _faults_per_step("kept")
    assert as_is > 500  # glibc maps fresh pages for the step's large blocks every time
    assert kept < as_is / 10
