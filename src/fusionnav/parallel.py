"""Independent work side by side, each piece in its own process: training runs, closed-loop trials.

A small net on one torch thread leaves much of a 2-core CPU idle (the optimizer step, Python and
Lightning overhead run on one core while the loader process waits), so two training runs at once
finish in about 0.6x the time of running them one after the other, with results identical to a
sequential run: each process keeps its run's seed, thread count and loader workers.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import TypeVar

from fusionnav.reporting import report_on_stdout, reporting_on_stdout

Task = TypeVar("Task")
Result = TypeVar("Result")


def _one_torch_thread() -> None:
    import torch

    torch.set_num_threads(1)


def _start_child(report: bool, initializer: Callable | None, initargs: tuple) -> None:
    """A child's start: the parent's report lines setting, then `initializer` (default: one torch thread)."""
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
        initargs=(reporting_on_stdout(), initializer, initargs),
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
