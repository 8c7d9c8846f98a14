"""The simulator as a car platform: `HallwaySim` behind the car's Camera and Actuator.

The adapter steps the simulation when the actuator is applied (one control period of
simulation time per tick) and its camera returns the newest rendered image, stamped on the
car's clock, with the simulator's ground truth as frame metadata; its odometer is the path the
simulated car drove (what wheel odometry would measure, without its error). `SIM` hands it to
the car's `drive` and `record` as the `sim` platform kind.
"""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from phone_side.car.cameras import CameraFrame
from phone_side.car.platforms import Platform, PlatformKind
from shared import Clock

if TYPE_CHECKING:  # the simulator imports PyBullet: only when a platform opens
    from phone_side.lab.sim.hallway_sim import Outcome


class Simulator(Protocol):
    """The part of HallwaySim the adapter uses."""

    def reset(self, seed: int | None = None) -> np.ndarray: ...
    def step(self, steering: float, throttle: float) -> Any: ...
    def frame_meta(self) -> dict[str, Any]: ...
    def close(self) -> None: ...
    @property
    def pose(self) -> tuple[float, float, float]: ...


class SimPlatform:
    """HallwaySim as a Camera (`.camera`) and an Actuator (`.actuator`), run in episodes."""

    def __init__(self, sim: Simulator, clock: Clock) -> None:
        self.sim = sim
        self.clock = clock
        self.camera = _SimCamera()
        self.actuator = _SimActuator(self)
        self.odometer = PathOdometer()
        self.done = False
        self.outcome: Outcome | None = None  # once an episode ended
        self.steps = 0

    def reset(self, seed: int | None = None) -> None:
        """Start an episode; the first image is the camera's newest frame."""
        self.done, self.outcome, self.steps = False, None, 0
        self._show(self.sim.reset(seed))
        self.odometer.moved_to(self.sim.pose, teleported=True)

    def close(self) -> None:
        self.sim.close()

    def __enter__(self) -> SimPlatform:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def as_platform(self) -> Platform:
        return Platform(
            "sim", self.camera, self.actuator, "sim", episodes=self, stepped=True,
            odometer=self.odometer, closers=[self.close],
        )  # fmt: skip

    def drive(self, steering: float, throttle: float) -> None:
        if self.done:  # the episode is over: hold still until the next reset
            return
        result = self.sim.step(steering, throttle)
        self.steps += 1
        self.odometer.moved_to(self.sim.pose)
        self._show(result.image)
        if result.done:
            self.done, self.outcome = True, result.outcome

    def _show(self, image_rgb: np.ndarray) -> None:
        self.camera.put(image_rgb, self.clock.now_ns(), self.sim.frame_meta())


class PathOdometer:
    """The path length the simulated car drove, summed over its steps."""

    def __init__(self) -> None:
        self._distance_m = 0.0
        self._at: tuple[float, float] | None = None

    def moved_to(self, pose: tuple[float, float, float], *, teleported: bool = False) -> None:
        """The car is at `pose` now; `teleported` (a new episode) adds no distance."""
        if self._at is not None and not teleported:
            self._distance_m += math.hypot(pose[0] - self._at[0], pose[1] - self._at[1])
        self._at = (pose[0], pose[1])

    def distance_m(self) -> float:
        return self._distance_m

    def on_command(self, throttle: float, now_ns: int) -> None:
        """The simulator's motion is measured; commands tell it nothing."""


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
        self._platform.drive(steering, throttle)

    def halt(self) -> None:
        """Nothing to do: the simulated car moves only when the loop steps it."""

    def close(self) -> None:
        """Nothing to bring to a standstill; the simulator is closed by its platform."""


def _add_args(group: argparse._ArgumentGroup) -> None:
    group.add_argument("--scenario", default="S010", help="simulator scenario")
    group.add_argument(
        "--sim-camera",
        choices=("sim", "iphone"),
        help="the simulator's camera rig (default: the one the policy's camera profile takes)",
    )


def _open(args: argparse.Namespace, clock: Clock, rate_hz: float) -> Platform:
    from phone_side.car.policy.load import load_policy
    from phone_side.lab.sim.camera import rig_for_profile
    from phone_side.lab.sim.hallway_sim import HallwaySim
    from phone_side.lab.sim.scenario import load_scenario

    policy = getattr(args, "policy", None)  # a setting flag: absent unless given
    rig = args.sim_camera or rig_for_profile(load_policy(policy).profile.name)
    sim = HallwaySim(load_scenario(args.scenario), seed=args.seed, control_hz=rate_hz, camera=rig)
    return SimPlatform(sim, clock).as_platform()


SIM = PlatformKind("sim", _add_args, _open)
