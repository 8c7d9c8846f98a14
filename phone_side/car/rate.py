"""Pacing and rate measurement for fixed-rate loops (after openpilot's Ratekeeper).

`RateKeeper` paces a loop in real time and reports lag; `RateMeter` measures the achieved rate
on whatever clock the loop was given (wall time when paced, simulation time when driven).
"""

from __future__ import annotations

import collections
import time
from collections.abc import Callable

from shared import Clock, MonotonicClock


class RateKeeper:
    """Sleeps until the next period boundary; a period overrun is a missed deadline.

    After an overrun the schedule restarts from now instead of bursting to catch up, so one
    slow tick never causes a run of back-to-back ticks.
    """

    def __init__(
        self,
        rate_hz: float,
        *,
        clock: Clock | None = None,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if rate_hz <= 0:
            raise ValueError("rate_hz must be > 0")
        self.period_ns = round(1e9 / rate_hz)
        self._clock = clock if clock is not None else MonotonicClock()
        self._sleep = sleep
        self._next_ns: int | None = None
        self.frames = 0
        self.missed_deadlines = 0
        self.last_lag_s = 0.0  # how late the last tick ended, 0 when on time

    def keep_time(self) -> bool:
        """Call once per tick, after the work; returns True if this tick missed its deadline."""
        now_ns = self._clock.now_ns()
        if self._next_ns is None:
            self._next_ns = now_ns + self.period_ns
        remaining_ns = self._next_ns - now_ns
        self.frames += 1
        if remaining_ns < 0:
            self.missed_deadlines += 1
            self.last_lag_s = -remaining_ns / 1e9
            self._next_ns = now_ns + self.period_ns
            return True
        self.last_lag_s = 0.0
        self._sleep(remaining_ns / 1e9)
        self._next_ns += self.period_ns
        return False


class RateMeter:
    """Achieved rate over the last `window` ticks, in Hz on the given clock's time."""

    def __init__(self, window: int = 30) -> None:
        self._stamps_ns: collections.deque[int] = collections.deque(maxlen=window + 1)

    def tick(self, now_ns: int) -> None:
        self._stamps_ns.append(now_ns)

    def reset(self) -> None:
        self._stamps_ns.clear()

    @property
    def hz(self) -> float:
        if len(self._stamps_ns) < 2:
            return 0.0
        span_ns = self._stamps_ns[-1] - self._stamps_ns[0]
        return (len(self._stamps_ns) - 1) * 1e9 / span_ns if span_ns > 0 else 0.0
