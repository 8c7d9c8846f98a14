"""Who gets the backend next: per-vehicle in-flight limit, a global limit, round-robin.

Runs on the event loop only (no locks). A vehicle is *ready* when it has a pending frame and
fewer than `max_inflight` requests running; ready vehicles wait in FIFO order for one of the
`max_concurrency` global slots. The frame is taken from the vehicle's slot only when its job
starts, so while it waits a newer frame still supersedes it: nothing queues behind a slow
model, and one busy vehicle never holds back another's turn.
"""

from __future__ import annotations

import asyncio
import collections
import time
from collections.abc import Awaitable, Callable

from advisor_server.intake import LatestSlots, RawFrame


class AtCapacity(Exception):
    """Every global slot is taken (an HTTP request is told to retry)."""


Job = Callable[[RawFrame, int], Awaitable[None]]
"""Judge one frame; the int is how long (ns) it waited for its vehicle's previous request."""


class Scheduler:
    def __init__(
        self, slots: LatestSlots, job: Job, *, max_inflight: int, max_concurrency: int
    ) -> None:
        self._slots = slots
        self._job = job
        self._max_inflight = max_inflight
        self._max_concurrency = max_concurrency
        self._inflight: dict[str, int] = {}
        self._freed_ns: dict[str, int] = {}  # when the vehicle last went below its limit
        self._ready: collections.deque[str] = collections.deque()
        self._ready_set: set[str] = set()
        self._active = 0
        self._tasks: set[asyncio.Task[None]] = set()
        self._closed = False

    @property
    def active(self) -> int:
        """Requests running now (frames and direct HTTP requests)."""
        return self._active

    def inflight(self, vehicle: str) -> int:
        return self._inflight.get(vehicle, 0)

    def wake(self) -> None:
        """The intake stored new frames: mark their vehicles ready and start what may start."""
        for vehicle in self._slots.woken():
            self._mark_ready(vehicle)
        self._pump()

    def try_acquire(self) -> bool:
        """A global slot for work outside the frame path (POST /v1/advise); never queues."""
        if self._closed or self._active >= self._max_concurrency:
            return False
        self._active += 1
        return True

    def release(self) -> None:
        self._active -= 1
        self._pump()

    async def close(self, grace_s: float) -> None:
        """Start nothing new; give running jobs `grace_s`, then cancel them."""
        self._closed = True
        if self._tasks:
            _, pending = await asyncio.wait(set(self._tasks), timeout=grace_s)
            for task in pending:
                task.cancel()
            if pending:
                await asyncio.wait(pending)

    def _mark_ready(self, vehicle: str) -> None:
        if vehicle not in self._ready_set and self.inflight(vehicle) < self._max_inflight:
            self._ready.append(vehicle)
            self._ready_set.add(vehicle)

    def _pump(self) -> None:
        while not self._closed and self._ready and self._active < self._max_concurrency:
            vehicle = self._ready.popleft()
            self._ready_set.discard(vehicle)
            raw = self._slots.take(vehicle)
            if raw is None:
                continue
            self._inflight[vehicle] = self.inflight(vehicle) + 1
            self._active += 1
            own_wait_ns = max(0, self._freed_ns.get(vehicle, 0) - raw.t_recv_ns)
            task = asyncio.get_running_loop().create_task(self._run(raw, own_wait_ns))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    def forget(self, vehicles: list[str]) -> None:
        for vehicle in vehicles:
            self._freed_ns.pop(vehicle, None)

    async def _run(self, raw: RawFrame, own_wait_ns: int) -> None:
        try:
            await self._job(raw, own_wait_ns)
        finally:
            self._freed_ns[raw.vehicle] = time.monotonic_ns()
            left = self.inflight(raw.vehicle) - 1
            if left:
                self._inflight[raw.vehicle] = left
            else:
                self._inflight.pop(raw.vehicle, None)
            self._active -= 1
            if self._slots.has(raw.vehicle):
                self._mark_ready(raw.vehicle)
            self._pump()
