"""The watchdog's stop reasons, and the paced loop stopping when it cannot keep time."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from phone_side.car.control_loop import ControlLoop, TickReport
from phone_side.car.rate import RateKeeper
from phone_side.car.settings import DriveSettings
from phone_side.car.watchdog import Watchdog
from shared import Command, ManualClock, Mode, MonotonicClock
from tests.car.helpers import VEHICLE, FakeAction, FakeCamera, RecordingActuator

MS = 1_000_000


def test_camera_stall_clears_itself_latched_reasons_need_resume() -> None:
    watchdog = Watchdog(max_missed_deadlines=3, camera_stall_s=0.1)
    watchdog.note_camera(0, None)
    assert watchdog.reasons == ("camera_stall",)
    watchdog.note_camera(50 * MS, 0)
    assert not watchdog.stopped
    for missed in (True, True, False, True, True):
        watchdog.note_deadline(missed)
    assert not watchdog.stopped  # not three in a row
    watchdog.note_deadline(True)
    assert watchdog.reasons == ("deadline",)
    watchdog.note_camera(60 * MS, 50 * MS)  # a fresh camera does not clear a latched stop
    assert watchdog.stopped
    watchdog.stop("operator")
    watchdog.note_camera(500 * MS, 50 * MS)
    assert watchdog.reasons == ("stop", "deadline", "camera_stall")
    watchdog.resume()
    assert watchdog.reasons == ("camera_stall",)
    watchdog.note_camera(510 * MS, 500 * MS)
    assert not watchdog.stopped
    assert watchdog.trips == {"stop": 1, "deadline": 1, "hung": 0, "camera_stall": 1}


def test_deadline_check_can_be_off() -> None:
    watchdog = Watchdog(max_missed_deadlines=0, camera_stall_s=0.5)
    watchdog.note_camera(0, 0)
    for _ in range(100):
        watchdog.note_deadline(True)
    assert not watchdog.stopped


def test_rate_keeper_reports_lag_and_does_not_burst() -> None:
    clock = ManualClock()
    slept: list[float] = []

    def sleep(seconds: float) -> None:
        slept.append(seconds)
        clock.advance_s(seconds)

    keeper = RateKeeper(10.0, clock=clock, sleep=sleep)
    assert not keeper.keep_time()  # first tick sets the schedule
    clock.advance_ns(250 * MS)  # a slow tick
    assert keeper.keep_time() and keeper.last_lag_s > 0.1
    clock.advance_ns(30 * MS)
    assert not keeper.keep_time()
    assert slept[-1] == pytest.approx(
        0.07
    )  # the schedule restarted from the late tick: no catch-up burst


class SlowPolicy:
    """Takes longer than a tick (not so long that it counts as hung): the paced loop misses
    every deadline."""

    def act(self, image_rgb: np.ndarray, instruction: Command | None) -> FakeAction:
        time.sleep(0.015)
        return FakeAction(0.0, 0.5, Command.MIDDLE)


def test_loop_that_cannot_keep_time_stops_the_car() -> None:
    clock = MonotonicClock()
    camera = FakeCamera(clock)
    actuator = RecordingActuator()
    loop = ControlLoop(
        DriveSettings(rate_hz=100.0, max_missed_deadlines=4),
        vehicle=VEHICLE,
        camera=camera,
        actuator=actuator,
        policy=SlowPolicy(),
        clock=clock,
    )

    def capture(report: TickReport) -> None:
        camera.capture()

    loop.run(threading.Event(), max_ticks=10, on_tick=capture)
    assert loop.watchdog.reasons[:1] == ("deadline",)
    assert loop.last is not None and loop.last.decision.mode is Mode.STOPPED
    assert actuator.applied[-1] == (0.0, 0.0)
