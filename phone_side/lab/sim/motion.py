"""Where a scripted moving obstacle is at simulation time t: a pure function, so runs replay."""

from __future__ import annotations

import itertools
import math

from phone_side.lab.sim.scenario import Motion, Obstacle


def pose_at(obstacle: Obstacle, t_s: float) -> tuple[float, float, float]:
    """(x_m, y_m, yaw_rad) of the obstacle at t_s; static obstacles never move.

    A moving obstacle faces its direction of travel (and keeps its last heading when stopped).
    """
    yaw0 = math.radians(obstacle.yaw_deg)
    if obstacle.motion is None:
        return obstacle.x_m, obstacle.y_m, yaw0
    points = [(obstacle.x_m, obstacle.y_m), *obstacle.motion.waypoints]
    return _along(points, obstacle.motion, max(0.0, t_s - obstacle.motion.start_delay_s), yaw0)


def swept_points(obstacle: Obstacle) -> list[tuple[float, float]]:
    """Every point the obstacle's centre can visit lies on the segments between these."""
    if obstacle.motion is None:
        return [(obstacle.x_m, obstacle.y_m)]
    return [(obstacle.x_m, obstacle.y_m), *obstacle.motion.waypoints]


def _along(
    points: list[tuple[float, float]], motion: Motion, t_s: float, yaw0: float
) -> tuple[float, float, float]:
    segments = [(a, b, math.dist(a, b)) for a, b in itertools.pairwise(points)]
    length_m = sum(s[2] for s in segments)
    if length_m <= 0.0:
        return points[0][0], points[0][1], yaw0
    d_m = motion.speed_mps * t_s
    backwards = False
    if motion.mode == "once":
        d_m = min(d_m, length_m)
    elif motion.mode == "loop":
        d_m = math.fmod(d_m, length_m)
    else:  # pingpong
        d_m = math.fmod(d_m, 2 * length_m)
        if d_m > length_m:
            d_m, backwards = 2 * length_m - d_m, True
    for i, ((ax, ay), (bx, by), seg_m) in enumerate(segments):
        if d_m <= seg_m or i == len(segments) - 1:
            u = 0.0 if seg_m == 0.0 else min(1.0, d_m / seg_m)
            yaw = math.atan2(by - ay, bx - ax) + (math.pi if backwards else 0.0)
            return ax + u * (bx - ax), ay + u * (by - ay), yaw
        d_m -= seg_m
    raise AssertionError("unreachable: the loop returns on the last segment")
