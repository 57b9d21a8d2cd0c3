"""The bounded queue in front of the model: one planning thread, a fixed number of waiting requests.

The CPU (or GPU) is the bottleneck of a plan, so a process plans one request at a time, in one worker
thread that owns the planner (the event loop stays free to read bodies, answer health checks and refuse).
A plan request takes a :class:`Slot` when it arrives, before its body is read, and keeps it until its plan
has finished (or been skipped): at most ``queue_size`` requests wait while one plans. A request that finds
every slot taken is refused at once with :class:`~pcfgrasp.service.errors.Busy` (503) and an estimate of
when a slot frees (the recent plan time), instead of waiting without bound.

A request whose time limit passes while it waits is answered 504 and its plan is skipped when its turn
comes; one that passes while it plans is answered 504 too, and the plan runs to its end (torch cannot be
interrupted) with its slot held until then, so the bound on the worker's backlog always holds.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from pcfgrasp.service.errors import Busy, PlanTimeout

__all__ = ["PlanQueue", "Slot"]


class _Skipped(Exception):
    """A queued plan whose request had already been answered (time limit) when its turn came."""


class _Job:
    """One plan on the worker thread: skipped when abandoned, timed when run."""

    def __init__(self, fn: Callable[[], Any]) -> None:
        self.fn = fn
        self.abandoned = False
        self.started = False
        self.submitted = time.perf_counter()
        self.wait_s = 0.0
        self.run_s = 0.0

    def __call__(self) -> Any:
        start = time.perf_counter()
        self.wait_s = start - self.submitted
        self.started = True
        if self.abandoned:
            raise _Skipped
        try:
            return self.fn()
        finally:
            self.run_s = time.perf_counter() - start


class Slot:
    """A place in the queue, taken by :meth:`PlanQueue.reserve`; :meth:`release` gives it back (at once,
    or when the slot's plan finishes if it is still running)."""

    def __init__(self, queue: PlanQueue) -> None:
        self._queue = queue
        self._freed = False
        self._pending: asyncio.Future[Any] | None = None

    def release(self) -> None:
        """Give the slot back; a plan still running keeps it until it ends. Idempotent."""
        if self._pending is not None and not self._pending.done():
            return
        self._free()

    def _free(self) -> None:
        if not self._freed:
            self._freed = True
            self._queue._release()


class PlanQueue:
    """At most ``queue_size`` requests waiting while one plans on a single worker thread.

    Call from the event loop's thread only (the counts are not locked).

    Args:
        queue_size: waiting requests allowed besides the one planning (>= 0).
        on_change: called with the number of slots in use whenever it changes (the queue gauge).
    """

    def __init__(self, queue_size: int, on_change: Callable[[int], None] | None = None) -> None:
        self.queue_size = int(queue_size)
        self.capacity = self.queue_size + 1
        self._in_use = 0
        self._on_change = on_change
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pcfgrasp-plan")
        self._plan_s: float | None = None
        self._closed = False

    @property
    def in_use(self) -> int:
        """Slots taken: requests being read, waiting or planning."""
        return self._in_use

    @property
    def closed(self) -> bool:
        """Whether the queue refuses new requests (the service is shutting down)."""
        return self._closed

    def retry_after_s(self) -> float:
        """Seconds until a slot is likely to free: the recent plan time (1 s before the first plan)."""
        return 1.0 if self._plan_s is None else max(0.05, round(self._plan_s, 2))

    def reserve(self) -> Slot:
        """Take a slot for a plan request.

        Raises:
            Busy: every slot is taken, or the service is shutting down (503 with ``Retry-After``).
        """
        if self._closed:
            raise Busy("shutting down: this server takes no new plan requests; retry on its successor",
                       retry_after_s=1.0, headers={"Connection": "close"})
        if self._in_use >= self.capacity:
            wait = self.retry_after_s()
            raise Busy(f"busy: {self._in_use} plan requests are queued or planning (queue size "
                       f"{self.queue_size} + 1 planning); retry after {wait:.2f} s", retry_after_s=wait)
        self._in_use += 1
        self._changed()
        return Slot(self)

    def _release(self) -> None:
        self._in_use -= 1
        self._changed()

    def _changed(self) -> None:
        if self._on_change is not None:
            self._on_change(self._in_use)

    async def run(self, slot: Slot, fn: Callable[[], Any], deadline: float) -> tuple[Any, float, float]:
        """Run ``fn()`` on the worker thread for the request holding ``slot``.

        Args:
            slot: the request's slot (held until ``fn`` has finished or been skipped).
            fn: the plan; its exceptions propagate.
            deadline: the request's time limit, on the event loop's clock (``loop.time()``).

        Returns:
            ``(fn's result, seconds waited in the queue, seconds planned)``.

        Raises:
            PlanTimeout: the deadline passed first (504); the plan is skipped if it has not started.
        """
        loop = asyncio.get_running_loop()
        job = _Job(fn)
        fut = loop.run_in_executor(self._executor, job)
        slot._pending = fut

        def done(f: asyncio.Future[Any]) -> None:
            slot._free()
            if not f.cancelled():
                f.exception()  # retrieved here: a skipped or abandoned plan's error is not "lost"

        fut.add_done_callback(done)
        try:
            result = await asyncio.wait_for(asyncio.shield(fut), timeout=max(0.0, deadline - loop.time()))
        except asyncio.TimeoutError:  # the builtin TimeoutError from Python 3.11 on
            job.abandoned = True
            state = "planning" if job.started else "still queued"
            raise PlanTimeout(f"timeout: no result within the request time limit (--timeout-s); {state} "
                              "when it expired") from None
        except asyncio.CancelledError:
            job.abandoned = True
            raise
        self._plan_s = job.run_s if self._plan_s is None else 0.8 * self._plan_s + 0.2 * job.run_s
        return result, job.wait_s, job.run_s

    async def call(self, fn: Callable[[], Any]) -> Any:
        """Run ``fn()`` on the worker thread outside the queue's slots (loading the planner)."""
        return await asyncio.get_running_loop().run_in_executor(self._executor, fn)

    def close(self) -> None:
        """Refuse new requests from now on (the ones holding slots still finish)."""
        self._closed = True

    def shutdown(self) -> None:
        """Stop the worker thread once its current job is done; queued jobs are dropped."""
        self._closed = True
        self._executor.shutdown(wait=False, cancel_futures=True)
