"""HallwaySim: one scenario, one PyBullet client, stepped in simulation time.

The car's platform in simulation: reset() -> image, step(steering, throttle) -> StepResult.
Time advances only in step(), by 1 / control_hz simulated seconds, however long rendering
takes, so results do not depend on the machine's speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from phone_side.car.dataset import LAYOUT_HW
from phone_side.lab.sim import oracle
from phone_side.lab.sim.bullet import p
from phone_side.lab.sim.camera import LIGHTING, Camera, Sensor, get_rig
from phone_side.lab.sim.car import CAR, CarSpec, bicycle_step
from phone_side.lab.sim.scenario import Scenario, load_scenario
from phone_side.lab.sim.world import World
from shared import Command

OFF_COURSE_YAW_RAD = math.radians(100.0)  # turned this far away from the goal: it went astray


@dataclass(frozen=True)
class Outcome:
    """How an episode ended. kind: success | collision | timeout | off_course.

    detail: what was hit ("cone_large#2", "wall_left"), or a short reason; t_s: simulated time.
    """

    kind: str
    detail: str
    t_s: float

    @property
    def success(self) -> bool:
        return self.kind == "success"


@dataclass(frozen=True)
class StepResult:
    image: np.ndarray  # (H, W, 3) uint8 RGB after the step
    t_s: float
    done: bool
    outcome: Outcome | None  # set when done


class HallwaySim:
    """The simulator. Call reset() before step(); close() (or use `with`) to free the client.

    seed: the first episode's seed; reset(None) uses the next one (seed, seed + 1, ...), so a
    sequence of episodes is reproducible too. camera: the rig ("sim": the policy's 320x160 input;
    "iphone": the paper's phone frame, 640x480, which the car's `iphone` profile crops); width,
    height and fov_deg (horizontal) override the `sim` rig's. lighting: override the scenario's
    preset ("normal", "dim", "backlight", "coloured"). The scenario's `camera` section moves the
    mount and adds sensor noise.
    """

    def __init__(
        self,
        scenario: Scenario | str | Path,
        seed: int = 0,
        width: int | None = None,
        height: int | None = None,
        fov_deg: float | None = None,
        control_hz: float = 30.0,
        lighting: str | None = None,
        camera: str = "sim",
    ) -> None:
        if not 1.0 <= control_hz <= 1000.0:
            raise ValueError(f"control_hz must be in [1, 1000], got {control_hz}")
        if lighting is not None and lighting not in LIGHTING:
            raise ValueError(f"lighting must be one of {', '.join(LIGHTING)}, got {lighting!r}")
        self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        self.lighting = lighting or self.scenario.lighting
        self.control_hz = control_hz
        self.dt_s = 1.0 / control_hz
        rig = get_rig(camera)
        if rig.window is not None and (width, height, fov_deg) != (None, None, None):
            raise ValueError(f"the {rig.name} rig has its own frame size and field of view")
        self.camera_rig = rig.name
        self.car = _mounted(CAR, self.scenario)
        self.groups = oracle.obstacle_groups(self.scenario)
        self._next_seed = seed
        self.seed = seed
        self._client = p.connect(p.DIRECT)
        try:
            self._world = World(self.scenario, self._client, self.lighting, self.car)
            last = self.scenario.hallway.sections[-1]
            window = (self.scenario.hallway.length_m, last.center_y_m, 1.1)
            mount = self.scenario.camera
            self.width, self.height = width or rig.width, height or rig.height
            self._camera = Camera(
                self._client,
                self.width,
                self.height,
                (fov_deg or rig.fov_deg) + mount.fov_offset_deg,
                self.lighting,
                window,
                self.car,
                rig.window,
                rig.surround_scale,
                Sensor(mount.noise, mount.jpeg_quality),
            )
        except BaseException:
            p.disconnect(self._client)
            raise
        self._pose: tuple[float, float, float] | None = None
        self.t_s = 0.0
        self._steps = 0
        self.outcome: Outcome | None = None

    # ---- episode --------------------------------------------------------------------------

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Start an episode (start pose jittered by `seed`); returns the first image."""
        if seed is not None:
            self._next_seed = seed
        self.seed = self._next_seed
        self._next_seed += 1
        rng = np.random.default_rng(self.seed)
        start = self.scenario.start
        j = start.jitter
        dx, dy, dyaw = (float(v) for v in rng.uniform(-1.0, 1.0, 3) * (j.x_m, j.y_m, j.yaw_deg))
        self._pose = (start.x_m + dx, start.y_m + dy, math.radians(start.yaw_deg + dyaw))
        self.t_s, self._steps, self.outcome = 0.0, 0, None
        self._world.set_time(0.0)
        self._camera.reseed(self.seed)
        hit = self._world.first_contact(self._pose)
        if hit is not None:
            raise ValueError(f"{self.scenario.source}: start pose (seed {self.seed}) touches {hit}")
        return self._camera.render(self._pose)

    def step(self, steering: float, throttle: float) -> StepResult:
        """Drive for 1 / control_hz s. steering [-1, 1] (negative = left), throttle [0, 1]."""
        if self._pose is None:
            raise RuntimeError("HallwaySim.step() before reset()")
        if self.outcome is not None:
            raise RuntimeError(f"episode is over ({self.outcome.kind}); call reset()")
        if not (math.isfinite(steering) and math.isfinite(throttle)):
            raise ValueError(f"steering and throttle must be finite, got {steering}, {throttle}")
        steering = min(1.0, max(-1.0, steering))
        throttle = min(1.0, max(0.0, throttle))
        self._pose = bicycle_step(self._pose, steering, throttle, self.dt_s, self.car)
        self._steps += 1
        self.t_s = self._steps * self.dt_s
        self._world.set_time(self.t_s)
        self.outcome = self._judge(self._pose)
        image = self._camera.render(self._pose)
        return StepResult(image, self.t_s, self.outcome is not None, self.outcome)

    def _judge(self, pose: tuple[float, float, float]) -> Outcome | None:
        hit = self._world.first_contact(pose)
        if hit is not None:
            return Outcome("collision", hit, self.t_s)
        x_m, _, yaw = pose
        if abs(yaw) > OFF_COURSE_YAW_RAD:
            return Outcome("off_course", f"heading {math.degrees(yaw):.0f} deg", self.t_s)
        if x_m + self.car.half_length_m >= self.scenario.goal_x_m:
            return Outcome("success", "goal line reached", self.t_s)
        if self.t_s >= self.scenario.timeout_s - 1e-9:
            return Outcome("timeout", f"after {self.scenario.timeout_s:g} s", self.t_s)
        return None

    # ---- ground truth ---------------------------------------------------------------------

    @property
    def pose(self) -> tuple[float, float, float]:
        """(x_m, y_m, yaw_rad) of the car body's centre; yaw 0 = down the hallway."""
        if self._pose is None:
            raise RuntimeError("HallwaySim.pose before reset()")
        return self._pose

    def oracle_command(self) -> Command:
        """Ground-truth instruction at the current pose (see phone_side.lab.sim.oracle)."""
        return oracle.command_at(self.groups, self.pose[0], self.car)

    def geometry(self) -> tuple[float, float, float, float]:
        """The car's place in the scene now (`phone_side.car.dataset.GEOMETRY_FIELDS`)."""
        return oracle.geometry_at(self.groups, self.scenario.hallway, self.pose)

    def layout(self) -> np.ndarray:
        """What the policy's input shows now, a LAYOUT_CLASSES index per cell of LAYOUT_HW
        (uint8): the layout heads' target (docs/dataset.md)."""
        return self._world.classify(self._camera.segment(self.pose, *LAYOUT_HW))

    def frame_meta(self) -> dict[str, Any]:
        """Ground truth for a wire Frame's `meta` (msgpack-able: str, float, int only)."""
        x_m, y_m, yaw = (float(v) for v in self.pose)  # plain floats: numpy's are not msgpack
        end_x_m = self.scenario.hallway.length_m
        then = oracle.then_at(self.groups, x_m, end_x_m, self.car)
        return {
            "scenario": self.scenario.name,
            "oracle": self.oracle_command().value,
            "oracle_valid_for_m": round(oracle.span_at(self.groups, x_m, end_x_m, self.car), 3),
            **(
                {}
                if then is None
                else {"oracle_then": then[0].value, "oracle_then_valid_for_m": round(then[1], 3)}
            ),
            "t_sim_s": round(float(self.t_s), 6),
            "x_m": round(x_m, 4),
            "y_m": round(y_m, 4),
            "yaw_rad": round(yaw, 5),
            "seed": self.seed,
            "lighting": self.lighting,
        }

    # ---- lifetime -------------------------------------------------------------------------

    def close(self) -> None:
        if self._client >= 0:
            p.disconnect(self._client)
            self._client = -1

    def __enter__(self) -> HallwaySim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _mounted(car: CarSpec, scenario: Scenario) -> CarSpec:
    """The car with this scene's camera mount (height, pitch) where the scene gives one."""
    mount = scenario.camera
    if mount.height_m is not None:
        car = replace(car, camera_height_m=mount.height_m)
    if mount.pitch_deg is not None:
        car = replace(car, camera_pitch_rad=math.radians(mount.pitch_deg))
    return car
