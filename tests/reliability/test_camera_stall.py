"""The camera stops delivering mid-drive: the watchdog stops the car (zero throttle and
steering) within its configured `camera_stall_s`, judged per tick on the car's clock, and the
car drives again by itself once frames come back."""

from __future__ import annotations

import time

from shared import Mode
from tests.conftest import Loopback, wait_until
from tests.reliability.conftest import ON_TIME_TOLERANCE_S, FastCar

STALL_S = 0.3


def test_camera_stall_stops_the_car_within_its_configured_time(loopback: Loopback) -> None:
    car = FastCar(loopback.car, "car-1", camera_stall_s=STALL_S)
    try:
        car.start()
        assert wait_until(lambda: car.log.last_mode() is Mode.FALLBACK, timeout_s=5.0)
        time.sleep(0.5)
        car.camera.stalled = True
        last = car.camera.latest()
        assert wait_until(lambda: car.log.last_mode() is Mode.STOPPED, timeout_s=3.0)
        t_stopped_ns = car.log.first(Mode.STOPPED, last.t_capture_ns)
        assert t_stopped_ns is not None
        assert car.actuator.last == (0.0, 0.0)
        time.sleep(0.3)
        stopped_ticks = car.loop.ticks_by_mode[Mode.STOPPED]
        car.camera.stalled = False
        assert wait_until(lambda: car.log.last_mode() is Mode.FALLBACK, timeout_s=3.0)
    finally:
        car.close()
    stop_after_s = (t_stopped_ns - last.t_capture_ns) / 1e9
    print(f"camera stall: stopped {stop_after_s * 1e3:.0f} ms after the last frame")
    assert car.error is None
    # Stopped on the first tick after the stall limit: within one period (plus tolerance).
    assert STALL_S < stop_after_s <= STALL_S + 1.0 / car.rate_hz + ON_TIME_TOLERANCE_S
    assert car.loop.watchdog.trips["camera_stall"] == 1 and stopped_ticks >= 5
    # Every tick between the stall limit and recovery applied zero (the log has the modes).
    stalled = [
        m
        for t, m in zip(car.log.t_ns, car.log.modes, strict=True)
        if t_stopped_ns <= t < t_stopped_ns + 0.2e9
    ]
    assert stalled and set(stalled) == {Mode.STOPPED}
