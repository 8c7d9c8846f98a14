"""The car's odometers: dead reckoning from the commands, wheel odometry from the board's
readings."""

from __future__ import annotations

import pytest

from phone_side.car.odometry import DeadReckoning, WheelOdometry
from phone_side.car.openbot import BoardState
from shared import ManualClock

S = 1_000_000_000


def test_dead_reckoning_integrates_the_commanded_throttle() -> None:
    odometer = DeadReckoning(speed_mps=2.0)
    odometer.on_command(0.5, 0)
    odometer.on_command(1.0, 2 * S)  # 2 s at half throttle: 2 m
    odometer.on_command(0.0, 3 * S)  # 1 s at full throttle: 2 m
    odometer.on_command(0.0, 9 * S)
    assert odometer.distance_m() == pytest.approx(4.0)
    with pytest.raises(ValueError, match="> 0 m/s"):
        DeadReckoning(0.0)


def test_wheel_odometry_integrates_the_wheel_speeds() -> None:
    clock = ManualClock()
    readings: list[tuple[float, float] | None] = [None]
    odometer = WheelOdometry(lambda: readings[-1], wheel_diameter_m=0.1, now_ns=clock.now_ns)
    assert odometer.distance_m() == 0.0  # no reading yet: nothing driven
    readings.append((60.0, -60.0))  # one rev a second each, pivoting counts as driving
    clock.advance_ns(2 * S)
    assert odometer.distance_m() == pytest.approx(2 * 3.14159265 * 0.1)
    odometer.on_command(1.0, clock.now_ns())  # commands change nothing
    assert odometer.distance_m() == pytest.approx(2 * 3.14159265 * 0.1)


def test_wheel_odometry_reads_an_openbot_boards_wheel_messages() -> None:
    clock = ManualClock()
    board = BoardState()
    odometer = WheelOdometry(lambda: board.wheel_rpm, wheel_diameter_m=0.065, now_ns=clock.now_ns)
    odometer.distance_m()
    board.parse("w120.0,120.0")  # both wheels at 2 rev/s
    clock.advance_ns(S)
    assert odometer.distance_m() == pytest.approx(2 * 3.14159265 * 0.065)
