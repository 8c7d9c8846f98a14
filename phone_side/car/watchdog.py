"""The watchdog: decides whether the car may move at all (design brief section 6).

Stop reasons:
- `stop`: an operator's stop Control; latched until a resume.
- `deadline`: the loop missed its deadline `max_missed_deadlines` times in a row; latched
  until a resume (a loop that cannot keep time must not drive off again by itself). 0 turns
  this off (the simulator, whose time advances per tick, so a late tick harms nothing).
- `camera_stall`: the newest camera frame is older than `camera_stall_s`, or there is none yet;
  clears by itself as soon as fresh frames arrive.
A resume clears the latched reasons only; a stalled camera still keeps the car stopped.
"""

from __future__ import annotations

import logging

log = logging.getLogger(__name__)

STOP_REASONS = ("stop", "deadline", "camera_stall")


class Watchdog:
    """`max_missed_deadlines` 0 turns the deadline stop off (the limits are DriveSettings')."""

    def __init__(self, *, max_missed_deadlines: int, camera_stall_s: float) -> None:
        if max_missed_deadlines < 0:
            raise ValueError("max_missed_deadlines must be >= 0")
        if camera_stall_s <= 0:
            raise ValueError("camera_stall_s must be > 0")
        self.max_missed_deadlines = max_missed_deadlines
        self.camera_stall_s = camera_stall_s
        self._camera_stall_ns = round(camera_stall_s * 1e9)
        self._latched: set[str] = set()
        self._camera_stalled = True  # no frame seen yet
        self._missed_in_row = 0
        self.trips = {reason: 0 for reason in STOP_REASONS}

    @property
    def reasons(self) -> tuple[str, ...]:
        """Why the car is stopped now, in STOP_REASONS order; empty when it may drive."""
        active = self._latched | ({"camera_stall"} if self._camera_stalled else set())
        return tuple(r for r in STOP_REASONS if r in active)

    @property
    def stopped(self) -> bool:
        return bool(self._latched) or self._camera_stalled

    def note_camera(self, now_ns: int, t_capture_ns: int | None) -> None:
        """Judge the newest frame's capture time against now, once per tick."""
        stalled = t_capture_ns is None or now_ns - t_capture_ns > self._camera_stall_ns
        if stalled and not self._camera_stalled:
            self.trips["camera_stall"] += 1
            log.warning("camera stalled: no new frame for %.2f s", self.camera_stall_s)
        elif not stalled and self._camera_stalled:
            log.info("camera delivering")
        self._camera_stalled = stalled

    def note_deadline(self, missed: bool) -> None:
        """Report whether the tick just finished missed its deadline (the paced loop only)."""
        limit = self.max_missed_deadlines
        self._missed_in_row = self._missed_in_row + 1 if missed else 0
        if limit and self._missed_in_row >= limit:
            self._latch("deadline", f"{self._missed_in_row} deadlines missed in a row")

    def stop(self, reason: str = "") -> None:
        self._latch("stop", f"stop command {reason!r}" if reason else "stop command")

    def resume(self) -> None:
        if self._latched:
            log.info("resume: clearing %s", ", ".join(sorted(self._latched)))
        self._latched.clear()
        self._missed_in_row = 0

    def _latch(self, reason: str, message: str) -> None:
        if reason not in self._latched:
            self._latched.add(reason)
            self.trips[reason] += 1
            log.warning("watchdog stop: %s", message)
