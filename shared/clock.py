"""Clocks. Durations and freshness use a monotonic clock in nanoseconds, never wall time.

The car judges instruction age on its own clock only; the simulator and tests inject their own.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    def now_ns(self) -> int:
        """Monotonic nanoseconds; only differences between two readings mean anything."""
        ...


class MonotonicClock:
    """The machine's monotonic clock (`time.monotonic_ns`)."""

    def now_ns(self) -> int:
        return time.monotonic_ns()


class ManualClock:
    """A clock that moves only when told: simulation time and tests. Thread-safe."""

    def __init__(self, start_ns: int = 0) -> None:
        if start_ns < 0:
            raise ValueError("start_ns must be >= 0")
        self._now_ns = start_ns
        self._lock = threading.Lock()

    def now_ns(self) -> int:
        with self._lock:
            return self._now_ns

    def advance_ns(self, delta_ns: int) -> int:
        """Move forward by `delta_ns` (>= 0) and return the new time."""
        if delta_ns < 0:
            raise ValueError("a clock never goes back")
        with self._lock:
            self._now_ns += delta_ns
            return self._now_ns

    def advance_s(self, delta_s: float) -> int:
        return self.advance_ns(round(delta_s * 1e9))
