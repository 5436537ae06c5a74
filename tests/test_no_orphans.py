"""No child outlives its main process: kill the main process alone, by SIGKILL, and every process it
started is gone within a few seconds (read from /proc, so Linux only)."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads processes from /proc (Linux)")

SRC = Path(__file__).resolve().parents[1] / "src"
GONE_WITHIN_S = 5.0


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, parent pid) of a process, None when it no longer exists."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return fields[0], int(fields[1])


def descendants(pid: int) -> set[int]:
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (stat := _stat(int(entry.name))) is not None:
            parents[int(entry.name)] = stat[1]
    found, frontier = set(), {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def running(pids: set[int]) -> set[int]:
    return {pid for pid in pids if (stat := _stat(pid)) is not None and stat[0] not in "ZX"}


def kill_main_and_wait(command: list[str], children_expected: int, settle_s: float = 1.0) -> set[int]:
    """Start `command`, wait until it has `children_expected` processes below it and let them work
    `settle_s`, SIGKILL the main process alone; returns the processes below it still running
    GONE_WITHIN_S later."""
    env = {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    main = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while len(running(descendants(main.pid))) < children_expected:
            assert main.poll() is None, f"{command} ended before starting its children"
            assert time.monotonic() < deadline, f"{command} did not start {children_expected} children"
            time.sleep(0.1)
        time.sleep(settle_s)
        children = running(descendants(main.pid))
    finally:
        main.send_signal(signal.SIGKILL)
        main.wait()
    deadline = time.monotonic() + GONE_WITHIN_S
    while running(children) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = running(children)
    for pid in left:  # do not leave them to the next test
        os.kill(pid, signal.SIGKILL)
    return left


def test_a_parallel_runs_children_exit_when_its_main_process_is_killed():
    script = (
        "import os, time; from fusionnav.parallel import run_side_by_side; "
        "list(run_side_by_side(time.sleep, [60, 60], 2, initializer=os.getpid))"
    )
    assert kill_main_and_wait([sys.executable, "-c", script], children_expected=2) == set()


def test_sim_record_workers_exit_when_its_main_process_is_killed(tmp_path):
    pytest.importorskip("mujoco", reason="sim record needs the simulator (pip install 'fusionnav[sim]')")
    command = [sys.executable, "-m", "fusionnav.cli", "sim", "record", "--episodes", "6", "--workers", "3"]
    command += ["--out", str(tmp_path / "data"), "--world-param", "length_m=5", "--no-progress"]
    assert kill_main_and_wait(command, children_expected=2, settle_s=2.0) == set()
