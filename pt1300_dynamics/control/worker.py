"""A background thread for the node's multi-point trajectories (no rclpy).

A ``max_points`` trajectory takes the node ~40-100 ms to parse, differentiate, feed through the
dynamics, serialise and publish; computed in the executor's thread it held a 1 kHz setpoint
stream for that long (~240 setpoints late per 50 000-point trajectory, docs/NODE.md). Here it is
computed on one worker thread while the executor keeps answering setpoints: numpy releases the
GIL in its array loops, so the two threads share the interpreter at a fine grain.

Order and bounds:

* Jobs run one at a time, in arrival order.
* Waiting jobs are bounded by their point count (``max_waiting`` points; the running job is not
  counted): when a new job does not fit, the oldest waiting ones are *superseded* (dropped, and
  handed back to the caller to be reported), so a flood of large trajectories holds at most two
  of them in memory and the newest always gets computed (latest-wins, as the input queue).
* Results are collected by :meth:`TrajectoryWorker.results` on the caller's thread (the
  executor's); ``wake`` is called from the worker after each result to get it there.
* ``compute`` should raise only the errors it means as refusals; anything else is caught and
  handed back as a :class:`Failed` result with its traceback, and the worker keeps serving.
"""

from __future__ import annotations

import threading
import traceback
from collections import deque
from collections.abc import Callable
from typing import Any, NamedTuple

__all__ = ['TrajectoryWorker', 'Done', 'Failed']


class Done(NamedTuple):
    """The result of job ``seq``: what ``compute`` returned, or the refusal it raised."""

    seq: int
    value: Any
    error: BaseException | None


class Failed(NamedTuple):
    """Job ``seq`` raised something ``compute`` did not mean (a bug): its traceback."""

    seq: int
    traceback: str


class _Job(NamedTuple):
    seq: int
    cost: int
    payload: Any


class TrajectoryWorker:
    """One daemon thread running ``compute(payload)`` for submitted jobs, in order.

    Parameters
    ----------
    compute : callable
        ``compute(payload) -> value``, run on the worker thread. Exceptions of the types in
        ``refusals`` are results too (``Done.error``); other exceptions give :class:`Failed`.
    wake : callable
        Called on the worker thread after each result is queued (thread-safe; e.g. resetting an
        executor timer).
    max_waiting : int
        Largest total ``cost`` (points) of the jobs waiting behind the running one.
    refusals : tuple of exception types
    name : str
        The thread's name.
    """

    def __init__(
        self,
        compute: Callable[[Any], Any],
        wake: Callable[[], None],
        max_waiting: int,
        refusals: tuple = (ValueError,),
        name: str = 'trajectory-worker',
    ) -> None:
        self._compute = compute
        self._wake = wake
        self.max_waiting = int(max_waiting)
        self._refusals = tuple(refusals)
        self._waiting = deque()
        self._waiting_cost = 0
        self._running = None
        self._results = deque()
        self._cond = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------------------- caller side
    def submit(self, seq: int, cost: int, payload: Any) -> list:
        """Queue a job; return the ``seq`` of the waiting jobs it superseded (oldest first).

        ``cost`` is clipped to ``[1, max_waiting]``: a job over the bound (``compute`` will
        refuse it) supersedes every waiting job and waits alone, and the next job supersedes
        it in turn.
        """
        cost = max(1, min(int(cost), self.max_waiting))
        dropped = []
        with self._cond:
            if self._closed:
                raise RuntimeError('TrajectoryWorker is closed')
            while self._waiting and self._waiting_cost + cost > self.max_waiting:
                old = self._waiting.popleft()
                self._waiting_cost -= old.cost
                dropped.append(old.seq)
            self._waiting.append(_Job(seq, cost, payload))
            self._waiting_cost += cost
            self._cond.notify()
        return dropped

    def results(self) -> list:
        """The results that arrived since the last call, in completion (= arrival) order."""
        out = []
        while True:
            try:
                out.append(self._results.popleft())
            except IndexError:
                return out

    @property
    def waiting(self) -> int:
        """Number of jobs waiting (not counting the running one)."""
        return len(self._waiting)

    @property
    def busy(self) -> bool:
        """True while a job runs or waits, or a result has not been collected."""
        return bool(self._running is not None or self._waiting or self._results)

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Block until no job runs or waits; False on timeout (results may be pending)."""
        with self._cond:
            return self._cond.wait_for(lambda: self._running is None and not self._waiting, timeout)

    def close(self, timeout: float = 5.0) -> None:
        """Stop taking jobs, drop the waiting ones, let the running one finish, join."""
        with self._cond:
            self._closed = True
            self._waiting.clear()
            self._waiting_cost = 0
            self._cond.notify_all()
        self._thread.join(timeout)

    # ------------------------------------------------------------------------------- worker side
    def _run(self):
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._waiting or self._closed)
                if self._closed:
                    return
                job = self._waiting.popleft()
                self._running = job.seq
                self._waiting_cost -= job.cost
            try:
                result = Done(job.seq, self._compute(job.payload), None)
            except self._refusals as exc:
                result = Done(job.seq, None, exc)
            except Exception:  # a bug in compute: report it, keep serving
                result = Failed(job.seq, traceback.format_exc())
            self._results.append(result)
            del job, result
            try:
                self._wake()
            except Exception:  # the executor is gone (shutdown): nothing to wake
                pass
            with self._cond:
                self._running = None
                self._cond.notify_all()
