"""The watchdog: decides whether the car may move at all (design brief section 6).

Stop reasons:
- `stop`: an operator's stop Control; latched until a resume.
- `deadline`: the loop missed its deadline `max_missed_deadlines` times in a row; latched
  until a resume (a loop that cannot keep time must not drive off again by itself). 0 turns
  this off (the simulator, whose time advances per tick, so a late tick harms nothing).
- `hung`: a tick has not finished within that many periods (a stuck policy or camera read);
  judged by `HangGuard` from its own thread, which also halts the actuator; latched.
- `camera_stall`: the newest camera frame is older than `camera_stall_s`, or there is none yet;
  clears by itself as soon as fresh frames arrive.
A resume clears the latched reasons only; a stalled camera still keeps the car stopped.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

log = logging.getLogger(__name__)

STOP_REASONS = ("stop", "deadline", "hung", "camera_stall")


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
        self._lock = threading.Lock()  # the hang guard latches from its own thread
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

    def note_hung(self, running_s: float) -> None:
        """A tick has run `running_s` without finishing (from the hang guard's thread)."""
        self._latch("hung", f"a tick has not finished for {running_s:.2f} s")

    def stop(self, reason: str = "") -> None:
        self._latch("stop", f"stop command {reason!r}" if reason else "stop command")

    def resume(self) -> None:
        with self._lock:
            if self._latched:
                log.info("resume: clearing %s", ", ".join(sorted(self._latched)))
            self._latched.clear()
            self._missed_in_row = 0

    def _latch(self, reason: str, message: str) -> None:
        with self._lock:
            if reason in self._latched:
                return
            self._latched.add(reason)
            self.trips[reason] += 1
        log.warning("watchdog stop: %s", message)


class HangGuard:
    """Watches the paced loop from outside: when no tick has finished for `limit_s` (counted
    from the last one that did), it latches `hung` in the watchdog and calls `halt` once, so a
    tick stuck in the policy or a camera read cannot leave the car on its last command.

    The guard only ever stops the car; it never tells hardware that all is well (that is the
    loop's own `apply`). Timing starts at the first finished tick, so start-up is not judged.
    """

    def __init__(self, watchdog: Watchdog, halt: Callable[[], None], limit_s: float) -> None:
        if limit_s <= 0:
            raise ValueError("limit_s must be > 0")
        self._watchdog = watchdog
        self._halt = halt
        self.limit_s = limit_s
        self._last_s: float | None = None
        self._tripped = False
        self.trips = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="hang-guard", daemon=True)

    def tick_finished(self) -> None:
        """Called by the loop after every tick."""
        self._last_s = time.monotonic()
        self._tripped = False

    def __enter__(self) -> HangGuard:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _watch(self) -> None:
        while not self._stop.wait(self.limit_s / 4):
            last = self._last_s
            if last is None or self._tripped:
                continue
            running_s = time.monotonic() - last
            if running_s > self.limit_s:
                self._tripped = True
                self.trips += 1
                self._watchdog.note_hung(running_s)
                self._halt()
