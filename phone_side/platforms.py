"""Platforms: the camera + actuator pair a car drives with (sim, openbot, dry-run).

The simulator adapter steps the simulation when the actuator is applied (one control period
of simulation time per tick) and its camera returns the newest rendered image, stamped on the
car's clock, with the simulator's ground truth as frame metadata.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from phone_side.actuators import Actuator, DryRunActuator
from phone_side.cameras import Camera, CameraFrame, OpenCVCamera
from phone_side.openbot import BODIES, OpenBotActuator, open_serial
from shared import Clock

PLATFORMS = ("sim", "openbot", "dry-run")


class Simulator(Protocol):
    """The part of phone_side.sim.HallwaySim the adapter uses."""

    def reset(self, seed: int | None = None) -> np.ndarray: ...
    def step(self, steering: float, throttle: float) -> Any: ...
    def frame_meta(self) -> dict[str, Any]: ...
    def close(self) -> None: ...


class SimPlatform:
    """HallwaySim as a Camera (`.camera`) and an Actuator (`.actuator`)."""

    def __init__(self, sim: Simulator, clock: Clock) -> None:
        self.sim = sim
        self.clock = clock
        self.camera = _SimCamera()
        self.actuator = _SimActuator(self)
        self.done = False
        self.outcome: Any = None  # phone_side.sim.Outcome once an episode ended
        self.steps = 0

    def reset(self, seed: int | None = None) -> None:
        """Start an episode; the first image is the camera's newest frame."""
        self.done, self.outcome, self.steps = False, None, 0
        self._show(self.sim.reset(seed))

    def close(self) -> None:
        self.sim.close()

    def __enter__(self) -> SimPlatform:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _drive(self, steering: float, throttle: float) -> None:
        if self.done:  # the episode is over: hold still until the next reset
            return
        result = self.sim.step(steering, throttle)
        self.steps += 1
        self._show(result.image)
        if result.done:
            self.done, self.outcome = True, result.outcome

    def _show(self, image_rgb: np.ndarray) -> None:
        self.camera.put(image_rgb, self.clock.now_ns(), self.sim.frame_meta())


class _SimCamera:
    def __init__(self) -> None:
        self._latest: CameraFrame | None = None
        self._index = 0

    def put(self, image_rgb: np.ndarray, t_capture_ns: int, meta: dict[str, Any]) -> None:
        self._latest = CameraFrame(image_rgb, t_capture_ns, self._index, meta)
        self._index += 1

    def latest(self) -> CameraFrame | None:
        return self._latest

    def close(self) -> None:
        self._latest = None


class _SimActuator:
    def __init__(self, platform: SimPlatform) -> None:
        self._platform = platform

    def apply(self, steering: float, throttle: float) -> None:
        self._platform._drive(steering, throttle)

    def close(self) -> None:
        """Nothing to bring to a standstill; the simulator is closed by its platform."""


@dataclass
class Platform:
    """What a CLI drives with; `close` releases everything (actuator first: stop the car)."""

    name: str
    camera: Camera
    actuator: Actuator
    camera_profile: str  # for recorded routes
    sim: SimPlatform | None = None
    _closers: list[Callable[[], None]] = field(default_factory=list)

    def close(self) -> None:
        for closer in self._closers:
            closer()


def add_platform_args(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("platform")
    group.add_argument("--platform", choices=PLATFORMS, default="sim", help="what to drive")
    group.add_argument("--scenario", default="S010", help="simulator scenario")
    group.add_argument("--seed", type=int, default=0, help="first episode's seed")
    group.add_argument(
        "--camera", default="0", metavar="SRC",
        help="OpenCV source: device index, video file, or stream URL",
    )  # fmt: skip
    group.add_argument("--serial", default="/dev/ttyUSB0", help="OpenBot serial port")
    group.add_argument(
        "--body", choices=BODIES, default="rc", help="OpenBot body mapping (docs/car.md)"
    )
    group.add_argument(
        "--camera-profile", default="iphone",
        help="camera profile name recorded with routes from a real camera",
    )  # fmt: skip


def build_platform(args: argparse.Namespace, clock: Clock) -> Platform:
    """Open the platform named by `--platform` (heavy imports happen here, not at import)."""
    if args.platform == "sim":
        from phone_side.sim import HallwaySim, load_scenario

        sim = HallwaySim(load_scenario(args.scenario), seed=args.seed, control_hz=args.rate)
        adapter = SimPlatform(sim, clock)
        return Platform("sim", adapter.camera, adapter.actuator, "sim", adapter, [adapter.close])
    camera = OpenCVCamera(args.camera, clock)
    try:
        if args.platform == "openbot":
            actuator: Actuator = OpenBotActuator(open_serial(args.serial), body=args.body)
        else:
            actuator = DryRunActuator(args.rate)
    except BaseException:
        camera.close()
        raise
    return Platform(
        args.platform, camera, actuator, args.camera_profile, None, [actuator.close, camera.close]
    )
