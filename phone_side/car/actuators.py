"""Actuators: where the loop's steering and throttle go. `apply` must return at once."""

from __future__ import annotations

import logging
from typing import Protocol

log = logging.getLogger(__name__)


class Actuator(Protocol):
    def apply(self, steering: float, throttle: float) -> None:
        """steering in [-1, 1] (positive turns right), throttle in [0, 1]; never blocks."""
        ...

    def halt(self) -> None:
        """Stand still now; may be called from any thread (the hang guard's) while `apply`
        is stuck elsewhere, and proves nothing about the loop (no heartbeat)."""
        ...

    def close(self) -> None:
        """Bring the vehicle to a standstill and release the hardware."""
        ...


class DryRunActuator:
    """Drives nothing; logs what it would do (at DEBUG every tick, at INFO once a second)."""

    def __init__(self, rate_hz: float = 30.0) -> None:
        self._every = max(1, round(rate_hz))
        self.applied = 0
        self.last: tuple[float, float] = (0.0, 0.0)

    def apply(self, steering: float, throttle: float) -> None:
        self.last = (steering, throttle)
        self.applied += 1
        level = logging.INFO if self.applied % self._every == 1 else logging.DEBUG
        log.log(level, "dry-run: steering %+.3f throttle %.3f", steering, throttle)

    def halt(self) -> None:
        self.last = (0.0, 0.0)
        log.warning("dry-run: halted")

    def close(self) -> None:
        self.last = (0.0, 0.0)
        log.info("dry-run: stopped after %d commands", self.applied)
