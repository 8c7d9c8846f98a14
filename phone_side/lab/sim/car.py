"""The ego car: an RC car of OpenBot scale driven by a kinematic bicycle model.

Kinematic, not dynamic, on purpose: the pose is set each step from the model, so runs are
exactly reproducible and cheap; contact is only detected (it ends the episode), never resolved.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class CarSpec:
    """Sizes in metres; the pose is the centre of the body footprint."""

    length_m: float = 0.35
    width_m: float = 0.2
    height_m: float = 0.12
    ground_clearance_m: float = 0.02
    wheelbase_m: float = 0.25
    max_steer_rad: float = math.radians(30.0)
    max_speed_mps: float = 1.0
    camera_forward_m: float = 0.15  # from the body centre
    camera_height_m: float = 0.18
    camera_pitch_rad: float = math.radians(-6.0)  # negative looks down

    @property
    def half_length_m(self) -> float:
        return self.length_m / 2


CAR = CarSpec()


def bicycle_step(
    pose: tuple[float, float, float],
    steering: float,
    throttle: float,
    dt_s: float,
    car: CarSpec = CAR,
) -> tuple[float, float, float]:
    """Advance (x_m, y_m, yaw_rad) by dt_s. steering in [-1, 1], negative = left (the paper's
    sign); throttle in [0, 1] scales max_speed_mps. Centre-of-body bicycle with slip angle beta.
    """
    x_m, y_m, yaw = pose
    speed_mps = throttle * car.max_speed_mps
    delta = -steering * car.max_steer_rad  # y is LEFT, so a left (negative) command turns +yaw
    beta = math.atan(0.5 * math.tan(delta))  # the centre sits half way between the axles
    x_m += speed_mps * math.cos(yaw + beta) * dt_s
    y_m += speed_mps * math.sin(yaw + beta) * dt_s
    yaw += speed_mps / (car.wheelbase_m / 2) * math.sin(beta) * dt_s
    return x_m, y_m, math.atan2(math.sin(yaw), math.cos(yaw))


def steering_for_curvature(curvature_per_m: float, car: CarSpec = CAR) -> float:
    """The steering command whose rear-axle path has this curvature (positive = turning left)."""
    delta = math.atan(curvature_per_m * car.wheelbase_m)
    return max(-1.0, min(1.0, -delta / car.max_steer_rad))
