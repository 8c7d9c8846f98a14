"""A tick that hangs stops the car from outside the loop's thread, and stays stopped."""

from __future__ import annotations

import threading
from typing import Any

from phone_side.car.control_loop import ControlLoop
from phone_side.car.settings import DriveSettings
from phone_side.car.watchdog import Watchdog
from shared import Control, ControlAction, MonotonicClock, encode
from tests.car.helpers import VEHICLE, FakeLink, HangingPolicy, LiveCamera, RecordingActuator
from tests.conftest import wait_until


def _loop(
    settings: DriveSettings, actuator: RecordingActuator, policy: HangingPolicy, **wiring: Any
) -> ControlLoop:
    """A paced loop on the wall clock with an always-fresh camera."""
    clock = MonotonicClock()
    return ControlLoop(
        settings, vehicle=VEHICLE, camera=LiveCamera(clock), actuator=actuator, policy=policy,
        clock=clock, **wiring,
    )  # fmt: skip


def test_a_hung_tick_halts_the_actuator_before_it_returns() -> None:
    actuator = RecordingActuator()
    policy = HangingPolicy(hang_at=10)
    link = FakeLink()
    # 5 periods at 50 Hz: 0.1 s
    loop = _loop(DriveSettings(rate_hz=50.0, max_missed_deadlines=5), actuator, policy, link=link)
    stop = threading.Event()
    runner = threading.Thread(target=loop.run, args=(stop,), kwargs={"max_ticks": 400})
    runner.start()
    try:
        assert policy.hanging.wait(5.0)
        assert actuator.applied[-1][1] > 0  # it was driving when the tick hung
        # Stopped while the tick is still stuck: the guard, not the loop, did it.
        assert wait_until(lambda: bool(actuator.halts), timeout_s=3.0)
        assert not policy.release.is_set()
        assert "hung" in loop.watchdog.reasons
        applied_before = len(actuator.applied)
        policy.release.set()
        assert wait_until(lambda: len(actuator.applied) > applied_before + 5, timeout_s=3.0)
        # The stuck tick's own result is not applied, nor anything after: the stop latched.
        assert set(actuator.applied[applied_before:]) == {(0.0, 0.0)}
        link.controls.append(encode(Control(vehicle=VEHICLE, action=ControlAction.RESUME)))
        assert wait_until(lambda: actuator.applied[-1][1] > 0, timeout_s=3.0)
    finally:
        policy.release.set()
        stop.set()
        runner.join(timeout=5.0)
    assert len(actuator.halts) == 1
    assert loop.watchdog.trips["hung"] == 1


def test_no_guard_where_late_ticks_harm_nothing() -> None:
    """A stepped platform (deadline stop off) runs without a hang guard."""
    actuator = RecordingActuator()
    policy = HangingPolicy(hang_at=3)
    loop = _loop(DriveSettings(rate_hz=50.0), actuator, policy, stepped=True)
    threading.Timer(0.3, policy.release.set).start()
    loop.run(threading.Event(), max_ticks=5)
    assert actuator.halts == []
    assert loop.watchdog.trips["hung"] == 0


def test_the_watchdog_latches_hung_until_resume() -> None:
    watchdog = Watchdog(max_missed_deadlines=5, camera_stall_s=1.0)
    watchdog.note_camera(0, 0)
    watchdog.note_hung(0.4)
    assert watchdog.reasons == ("hung",)
    watchdog.note_camera(1, 1)
    assert watchdog.stopped
    watchdog.resume()
    assert not watchdog.stopped
