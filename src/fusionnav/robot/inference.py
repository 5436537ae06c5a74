"""Running the policy on one frame within a deadline: the part that keeps a slow policy from holding the loop.

Both runners answer `infer(policy, frame, budget_s)` with the policy's output, or None when it did
not answer within `budget_s` seconds (the loop then stops the base; a late answer is never used):

- `ThreadedInference`, on the robot: the policy runs in a worker thread and the loop waits for it
  only until the deadline, so a hung or slow policy cannot keep the loop from commanding zero.
  While the worker is still busy with an earlier frame, a new frame is not handed to it.
- `InlineInference`, in the simulator: the policy runs in the loop's own thread, timed on the
  loop's injected clock. The simulator's clock stands still while the policy thinks, so a trial
  stays synchronous and the same seed drives the same run.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

from fusionnav.robot.frames import Frame

Policy = Callable[..., float]  # policy(color_hwc_uint8, depth_hw_uint16, depth_scale_m) -> rad/s


class InlineInference:
    """Calls the policy in the caller's thread; an answer that took longer than the budget on `clock` is dropped."""

    def __init__(self, clock: Callable[[], float]):
        self.clock = clock

    def infer(self, policy: Policy, frame: Frame, budget_s: float) -> float | None:
        started = self.clock()
        output = float(policy(frame.color, frame.depth, frame.depth_scale_m))
        return output if self.clock() - started <= budget_s else None

    def close(self) -> None:
        pass


CLOSE_WAIT_S = 1.0  # how long closing waits for a policy call in flight


class ThreadedInference:
    """Calls the policy in one worker thread and waits for its answer `budget_s` seconds of real time at most.

    An error the policy raises reaches the caller: at once if it came within the budget, else at the
    next `infer`.
    """

    def __init__(self):
        self._changed = threading.Condition()
        self._job: tuple[Policy, Frame] | None = None  # waiting for the worker
        self._busy = False  # the worker holds a job it has not answered yet
        self._answer: tuple[float, Exception | None] | None = None  # of the last job, until taken
        self._worker: threading.Thread | None = None
        self._generation = 0  # a worker ends once this moves past the value it was started with

    def infer(self, policy: Policy, frame: Frame, budget_s: float) -> float | None:
        with self._changed:
            if self._busy:
                return None
            late, self._answer = self._answer, None
            if late is not None and late[1] is not None:
                raise late[1]
            if self._worker is None:
                self._worker = threading.Thread(
                    target=self._work, args=(self._generation,), name="fusionnav-policy", daemon=True
                )
                self._worker.start()
            self._job, self._busy = (policy, frame), True
            self._changed.notify_all()
            if not self._changed.wait_for(lambda: not self._busy, timeout=max(0.0, budget_s)):
                return None
            (output, error), self._answer = self._answer, None
        if error is not None:
            raise error
        return output

    def _work(self, generation: int) -> None:
        while True:
            with self._changed:
                self._changed.wait_for(lambda: self._job is not None or self._generation != generation)
                if self._generation != generation:
                    return
                (policy, frame), self._job = self._job, None
            try:
                answer = (float(policy(frame.color, frame.depth, frame.depth_scale_m)), None)
            except Exception as err:  # handed to the loop's thread, which ends the run
                answer = (math.nan, err)
            with self._changed:
                self._answer, self._busy = answer, False
                self._changed.notify_all()

    def close(self) -> None:
        """Let the worker end, waiting up to `CLOSE_WAIT_S` for a policy call in flight to return, so the
        process does not exit under a native call (one stuck longer ends when its call returns, and does not
        keep the process alive); a later `infer` starts a new one."""
        with self._changed:
            self._generation += 1
            worker, self._worker = self._worker, None
            if self._job is not None:  # never taken: nobody will answer it
                self._job, self._busy = None, False
            self._changed.notify_all()
        if worker is not None and worker is not threading.current_thread():
            worker.join(timeout=CLOSE_WAIT_S)
