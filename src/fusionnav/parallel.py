"""Independent work side by side, each piece in its own process: training runs, closed-loop trials.

A small net on one torch thread leaves much of a 2-core CPU idle (the optimizer step, Python and
Lightning overhead run on one core while the loader process waits), so two training runs at once
finish in about 0.6x the time of running them one after the other, with results identical to a
sequential run: each process keeps its run's seed, thread count and loader workers.

No child outlives the process that started it, even one killed by SIGKILL: every child calls
`exit_with_parent` as it starts (the pool here; `fusionnav sim record`'s workers through
`run_with_parent`), and a data
loader's workers follow their own parent by torch's watchdog.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import TypeVar

from fusionnav.reporting import report_on_stdout, reporting_on_stdout

Task = TypeVar("Task")
Result = TypeVar("Result")

PR_SET_PDEATHSIG = 1  # prctl option, from <linux/prctl.h>
PARENT_CHECK_PERIOD_S = 0.5  # where there is no parent-death signal


def exit_with_parent(parent_pid: int) -> None:
    """End this process as soon as `parent_pid`, the process that started it, is gone, however it died.

    On Linux the kernel sends this process SIGKILL when its parent dies (prctl's PR_SET_PDEATHSIG;
    it follows the parent thread that started this process, and every caller here starts its
    children from the thread that waits for them); elsewhere a thread checks the parent every
    PARENT_CHECK_PERIOD_S. What a child killed so was writing is left as a kill at any moment leaves it."""
    if _kill_me_with_parent():
        if os.getppid() != parent_pid:  # the parent died before the signal was set
            os._exit(1)
        return
    threading.Thread(target=_watch_parent, args=(parent_pid,), name="fusionnav-parent", daemon=True).start()


def run_with_parent(parent_pid: int, target: Callable, *args) -> None:
    """A child process's main: `target(*args)`, in a process that ends with `parent_pid` (`exit_with_parent`)."""
    exit_with_parent(parent_pid)
    target(*args)


def _kill_me_with_parent() -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        return ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(PARENT_CHECK_PERIOD_S)
    os._exit(1)


def _one_torch_thread() -> None:
    import torch

    torch.set_num_threads(1)


def _start_child(parent_pid: int, report: bool, initializer: Callable | None, initargs: tuple) -> None:
    """A child's start: bound to its parent's life, the parent's report lines setting, then `initializer`
    (default: one torch thread)."""
    exit_with_parent(parent_pid)
    if report:
        report_on_stdout()
    (initializer or _one_torch_thread)(*initargs)


def run_side_by_side(
    fn: Callable[[Task], Result],
    tasks: Iterable[Task],
    processes: int,
    initializer: Callable | None = None,
    initargs: tuple = (),
) -> Iterator[tuple[Task, Result]]:
    """Yield (task, fn(task)) as each finishes, `processes` at a time (in this process when 1 or
    with a single task).

    `initializer(*initargs)` runs once in every process that runs tasks, this one included when
    the tasks run here; without it, each child gets one torch thread. Children print the report
    lines (`fusionnav.reporting`) when this process does. `fn` must be a module-level
    function and the tasks picklable. The processes are spawned and not daemonic, so a task may
    start its own data loader workers. An exception in a task is raised here once the tasks
    already running have finished; the ones not yet started are dropped."""
    tasks = list(tasks)
    if processes <= 1 or len(tasks) <= 1:
        if initializer is not None:
            initializer(*initargs)
        for task in tasks:
            yield task, fn(task)
        return
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        min(processes, len(tasks)),
        mp_context=context,
        initializer=_start_child,
        initargs=(os.getpid(), reporting_on_stdout(), initializer, initargs),
    ) as pool:
        futures = {pool.submit(fn, task): task for task in tasks}
        try:
            for future in as_completed(futures):
                yield futures[future], future.result()
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise


@contextlib.contextmanager
def child_environment(**variables: str):
    """Environment variables set while child processes start (spawned children copy the
    environment at start), restored after; e.g. LP_NUM_THREADS="1": one Mesa thread per renderer
    when several renderers share the cores."""
    previous = {name: os.environ.get(name) for name in variables}
    os.environ.update(variables)
    try:
        yield
    finally:
        for name, value in previous.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
