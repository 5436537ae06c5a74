"""Independent training runs side by side, each in its own process.

A small net on one torch thread leaves much of a 2-core CPU idle (the optimizer step, Python and
Lightning overhead run on one core while the loader process waits), so two runs at once finish in
about 0.6x the time of running them one after the other, with results identical to a sequential
run: each process keeps its run's seed, thread count and loader workers.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import TypeVar

Task = TypeVar("Task")
Result = TypeVar("Result")


def _start_child() -> None:
    import torch

    torch.set_num_threads(1)


def run_side_by_side(fn: Callable[[Task], Result], tasks: Iterable[Task], processes: int) -> Iterator[tuple[Task, Result]]:
    """Yield (task, fn(task)) as each finishes, `processes` at a time (in this process when 1).

    `fn` must be a module-level function and the tasks picklable. The processes are not daemonic,
    so a run may start its own data loader workers. An exception in a task is raised here once the
    tasks already running have finished; the ones not yet started are dropped."""
    tasks = list(tasks)
    if processes <= 1 or len(tasks) <= 1:
        for task in tasks:
            yield task, fn(task)
        return
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(min(processes, len(tasks)), mp_context=context, initializer=_start_child) as pool:
        futures = {pool.submit(fn, task): task for task in tasks}
        try:
            for future in as_completed(futures):
                yield futures[future], future.result()
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise
