"""Platforms: the camera + actuator pair a car drives with.

The car brings two kinds, `openbot` (a camera and an OpenBot board over serial) and `dry-run`
(a camera and an actuator that only logs). Other kinds are handed in by whoever builds the
command line (the lab's simulator, `phone_side.lab.sim.platform`), so the runtime never imports
them. A kind that runs in episodes (a simulator) exposes them as `Episodes`.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from phone_side.car.actuators import Actuator, DryRunActuator
from phone_side.car.cameras import Camera, OpenCVCamera
from phone_side.car.odometry import Odometer, WheelOdometry
from phone_side.car.openbot import BODIES, OpenBotActuator, open_serial
from shared import Clock

CAR_PLATFORMS = ("openbot", "dry-run")


class Outcome(Protocol):
    """How an episode ended."""

    @property
    def kind(self) -> str: ...  # success | collision | timeout | off_course
    @property
    def detail(self) -> str: ...
    @property
    def t_s(self) -> float: ...


class Episodes(Protocol):
    """A platform that runs in episodes, each from a seed, each ending by itself."""

    def reset(self, seed: int) -> None: ...
    @property
    def done(self) -> bool: ...
    @property
    def outcome(self) -> Outcome | None: ...


@dataclass
class Platform:
    """What a CLI drives with; `close` releases everything (actuator first: stop the car).

    `stepped`: the platform's world advances one tick per actuator command (a simulator), so a
    late tick harms nothing and the missed-deadline stop is off by default.
    """

    name: str
    camera: Camera
    actuator: Actuator
    camera_profile: str  # for recorded routes
    episodes: Episodes | None = None
    stepped: bool = False
    odometer: Odometer | None = None  # None: the loop reckons distance from its commands
    closers: list[Callable[[], None]] = field(default_factory=list)

    def close(self) -> None:
        for closer in self.closers:
            closer()


@dataclass(frozen=True)
class PlatformKind:
    """A platform kind from outside the runtime: its flags and how to open it."""

    name: str
    add_args: Callable[[argparse._ArgumentGroup], None]
    open: Callable[[argparse.Namespace, Clock, float], Platform]  # args, clock, rate_hz


def add_platform_args(
    parser: argparse.ArgumentParser, kinds: Sequence[PlatformKind], default: str
) -> None:
    """`--platform` over the car's kinds and `kinds`, and every kind's flags."""
    group = parser.add_argument_group("platform")
    names = [*(kind.name for kind in kinds), *CAR_PLATFORMS]
    group.add_argument("--platform", choices=names, default=default, help="what to drive")
    group.add_argument("--seed", type=int, default=0, help="first episode's seed (simulator)")
    group.add_argument(
        "--camera", default="0", metavar="SRC",
        help="OpenCV source: device index, video file, or stream URL",
    )  # fmt: skip
    group.add_argument("--serial", default="/dev/ttyUSB0", help="OpenBot serial port")
    group.add_argument(
        "--body", choices=BODIES, default="rc", help="OpenBot body mapping (docs/car.md)"
    )
    group.add_argument(
        "--wheel-diameter", type=float, metavar="M",
        help="OpenBot with wheel encoders: the wheels' diameter in metres, for odometry from "
        "the board's wheel readings (default: dead reckoning from the commands)",
    )  # fmt: skip
    group.add_argument(
        "--camera-profile", default="iphone",
        help="camera profile name recorded with routes from a real camera",
    )  # fmt: skip
    for kind in kinds:
        kind.add_args(group)
    parser.set_defaults(platform_kinds={kind.name: kind for kind in kinds})


def build_platform(args: argparse.Namespace, clock: Clock, rate_hz: float) -> Platform:
    """Open the platform named by `--platform` for a loop at `rate_hz` (heavy imports happen
    here, not at import)."""
    kind: PlatformKind | None = args.platform_kinds.get(args.platform)
    if kind is not None:
        return kind.open(args, clock, rate_hz)
    camera = OpenCVCamera(args.camera, clock)
    odometer: Odometer | None = None
    try:
        if args.platform == "openbot":
            # The heartbeat stops when the loop has applied nothing for three periods.
            board = OpenBotActuator(
                open_serial(args.serial), body=args.body, live_within_s=max(0.1, 3.0 / rate_hz)
            )
            actuator: Actuator = board
            if args.wheel_diameter is not None:
                odometer = WheelOdometry(
                    lambda: board.board.wheel_rpm, args.wheel_diameter, clock.now_ns
                )
        else:
            actuator = DryRunActuator(rate_hz)
    except BaseException:
        camera.close()
        raise
    return Platform(
        args.platform, camera, actuator, args.camera_profile, odometer=odometer,
        closers=[actuator.close, camera.close],
    )  # fmt: skip
