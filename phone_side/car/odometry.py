"""How far the car has driven, so advice can be aged by distance as well as by time.

An instruction about the obstacles ahead holds until the car has passed them, however long the
advisor took: a car that waited for a slow answer may still use it, one that drove on may not.
Every odometer gives the path length driven since it started (monotonic, metres) and hears each
command the loop applies; only dead reckoning uses the commands.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Protocol

log = logging.getLogger(__name__)


class Odometer(Protocol):
    def distance_m(self) -> float:
        """Path length driven so far, never decreasing."""
        ...

    def on_command(self, throttle: float, now_ns: int) -> None:
        """The throttle the loop applied at `now_ns` (car clock)."""
        ...


class DeadReckoning:
    """Distance from the commanded throttle: `speed_mps` at full throttle, linear below it.

    For a body without wheel encoders. Its error grows with what it does not see: acceleration
    (a real car reaches its speed some 0.2-0.5 s after the command), load, slope, battery
    voltage, wheel slip; a calibrated `speed_mps` is typically within 10-30 % over a run. The
    car uses the distance to expire advice, so an odometer that reads long expires advice early
    (the car then waits for fresher advice, or takes up the answer's next decision a little
    early), one that reads short keeps it too long: calibrate `speed_mps` on the high side.
    """

    def __init__(self, speed_mps: float) -> None:
        if not speed_mps > 0:
            raise ValueError("speed at full throttle must be > 0 m/s")
        self.speed_mps = speed_mps
        self._distance_m = 0.0
        self._last: tuple[float, int] | None = None  # (throttle, since ns)

    def distance_m(self) -> float:
        return self._distance_m

    def on_command(self, throttle: float, now_ns: int) -> None:
        if self._last is not None:
            last_throttle, since_ns = self._last
            self._distance_m += self.speed_mps * last_throttle * max(0, now_ns - since_ns) / 1e9
        self._last = (min(1.0, max(0.0, throttle)), now_ns)


class WheelOdometry:
    """Distance from wheel speeds (rpm of the left and right wheels, as an OpenBot board with
    encoders reports them), integrated between readings on the car's clock.

    Its error is the wheel's effective diameter (tyre wear, load: a few %) and slip, far below
    dead reckoning's. `wheel_rpm` returns the newest reading, or None before the first.
    """

    def __init__(
        self,
        wheel_rpm: Callable[[], tuple[float, float] | None],
        wheel_diameter_m: float,
        now_ns: Callable[[], int],
    ) -> None:
        if not wheel_diameter_m > 0:
            raise ValueError("wheel diameter must be > 0 m")
        self._read = wheel_rpm
        self._now_ns = now_ns
        self.metres_per_rev = math.pi * wheel_diameter_m
        self._distance_m = 0.0
        self._last_ns: int | None = None
        self._warned = False

    def distance_m(self) -> float:
        rpm = self._read()
        now_ns = self._now_ns()
        if rpm is None and not self._warned:
            self._warned = True  # a board without encoders never reports: say so once
            log.warning("no wheel readings from the board yet: advice is aged by time only")
        if rpm is not None and self._last_ns is not None:
            revs_per_s = (abs(rpm[0]) + abs(rpm[1])) / 2 / 60
            dt_s = max(0, now_ns - self._last_ns) / 1e9
            self._distance_m += revs_per_s * self.metres_per_rev * dt_s
        self._last_ns = now_ns
        return self._distance_m

    def on_command(self, throttle: float, now_ns: int) -> None:
        """Wheel odometry measures; commands tell it nothing."""
