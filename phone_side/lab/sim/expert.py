"""The scripted expert: a smooth lateral path around each blocking group, on the planned side,
followed with pure pursuit. It demonstrates the routes the policy imitates and is the reference
driver for the oracle (following `sim.oracle_command()` it must succeed everywhere).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from phone_side.lab.sim import oracle
from phone_side.lab.sim.car import CAR, CarSpec, steering_for_curvature
from phone_side.lab.sim.hallway_sim import HallwaySim, Outcome
from phone_side.lab.sim.oracle import Group
from phone_side.lab.sim.scenario import Hallway, Scenario
from shared import Command

PASS_CLEARANCE_M = 0.42  # from the obstacle edge to the car's centre line, when the gap allows
PRE_M = 0.45  # at the target offset this far (car centre) before a group's near edge ...
POST_M = 0.35  # ... and until this far after its far edge
RAMP_IN_M = 1.6  # length of the cosine swerve into the offset
RAMP_OUT_M = 1.4  # and back to the centre line
LOOKAHEAD_M = 0.7  # pure-pursuit look-ahead from the rear axle


class Expert:
    """Drives `sim` along the planned side of every blocking obstacle group.

    plan: a Command (one route type for every group; act()'s label is that Command, as a
    training route is labelled by its type), a sequence of Commands (one per blocking group, in
    order along x), or "oracle" (ask sim.oracle_command() at every step). For the last two the
    label is the side taken for the next group, MIDDLE when none is near.
    """

    def __init__(
        self,
        sim: HallwaySim,
        plan: Command | Sequence[Command] | str = "oracle",
        cruise_throttle: float = 0.7,
    ) -> None:
        self.sim = sim
        self.cruise_throttle = cruise_throttle
        self._follow_oracle = plan == "oracle"
        self._route_label = plan if isinstance(plan, Command) else None
        self._sides: dict[int, Command] = {}
        blocking = [g for g in sim.groups if g.blocking]
        if isinstance(plan, Command):
            self._sides = {g.index: plan for g in blocking}
        elif not self._follow_oracle:
            if isinstance(plan, str) or len(plan) != len(blocking):
                raise ValueError(
                    f"plan must be a Command, 'oracle' or one Command per blocking group "
                    f"({len(blocking)} in {sim.scenario.name}), got {plan!r}"
                )
            self._sides = {g.index: Command(c) for g, c in zip(blocking, plan, strict=True)}

    def act(self) -> tuple[float, float, Command]:
        """(steering, throttle, label) for the sim's current pose."""
        x_m, y_m, yaw = self.sim.pose
        group = oracle.next_group(self.sim.groups, x_m, self.sim.car)
        if self._follow_oracle and group is not None:
            self._sides[group.index] = group.side
        if self._route_label is not None:
            label = self._route_label
        else:
            label = Command.MIDDLE if group is None else self._sides.get(group.index, group.side)
        car = self.sim.car
        target_x = x_m - car.wheelbase_m / 2 * math.cos(yaw) + LOOKAHEAD_M
        steering = pursue(self.reference_y(target_x) - y_m, yaw, car)
        return steering, expert_throttle(steering, self.cruise_throttle), label

    def reference_y(self, x_m: float) -> float:
        """The planned path: hallway centre plus the blended offsets of the committed groups."""
        hallway = self.sim.scenario.hallway
        center_m = hallway.center_y_at(x_m)
        total_w, offset_m = 0.0, 0.0
        for group in self.sim.groups:
            side = self._sides.get(group.index, Command.MIDDLE)
            if side is Command.MIDDLE:
                continue
            w = _window(x_m, group)
            if w > 0.0:
                total_w += w
                offset_m += w * (_target_y(group, side, hallway) - center_m)
        return center_m + offset_m / max(1.0, total_w)


def pursue(dy_m: float, yaw: float, car: CarSpec = CAR) -> float:
    """Pure-pursuit steering towards a path dy_m across from the car's centre (positive: left),
    LOOKAHEAD_M ahead of its rear axle, for a heading of yaw (rad, positive: left)."""
    dy = dy_m + car.wheelbase_m / 2 * math.sin(yaw)  # across from the rear axle
    alpha = math.atan2(dy, LOOKAHEAD_M) - yaw
    curvature = 2.0 * math.sin(alpha) / math.hypot(LOOKAHEAD_M, dy)
    return steering_for_curvature(curvature, car)


def expert_throttle(steering: float, cruise: float = 0.7) -> float:
    """The expert's throttle: the cruise, less a quarter of it at full steering."""
    return cruise * (1.0 - 0.25 * abs(steering))


def keep_centre(offset_m: float, yaw: float, car: CarSpec = CAR) -> tuple[float, float]:
    """(steering, throttle) the expert gives when told MIDDLE, from the car's offset from the
    centre line and heading alone (`dataset.GEOMETRY_FIELDS`): back to the centre line, as if
    the hall ran straight on. Training teaches V's MIDDLE row this on every frame
    (`--centre-weight`), not only where a route's label is MIDDLE."""
    steering = pursue(-offset_m, yaw, car)
    return steering, expert_throttle(steering)


def _window(x_m: float, g: Group) -> float:
    """0 -> 1 (cosine ramp in), 1 over the group, 1 -> 0 (ramp out); 0 elsewhere."""
    hold0, hold1 = g.x_min_m - PRE_M, g.x_max_m + POST_M
    if hold0 <= x_m <= hold1:
        return 1.0
    if hold0 - RAMP_IN_M < x_m < hold0:
        u = (x_m - (hold0 - RAMP_IN_M)) / RAMP_IN_M
    elif hold1 < x_m < hold1 + RAMP_OUT_M:
        u = 1.0 - (x_m - hold1) / RAMP_OUT_M
    else:
        return 0.0
    return (1.0 - math.cos(math.pi * u)) / 2.0


def _target_y(g: Group, side: Command, hallway: Hallway) -> float:
    """Lateral position for passing `g` on `side`: PASS_CLEARANCE_M off the obstacle edge, or
    the middle of the gap when it is narrower than twice that."""
    gap = g.gap(side)
    if gap is None:  # no gap on that side: aim at the wall (the plan was infeasible)
        right_m, left_m = hallway.walls_over(g.x_min_m, g.x_max_m)
        return left_m if side is Command.LEFT else right_m
    mid_m = (gap.y_lo_m + gap.y_hi_m) / 2
    if side is Command.LEFT:
        return min(gap.y_lo_m + PASS_CLEARANCE_M, mid_m)
    return max(gap.y_hi_m - PASS_CLEARANCE_M, mid_m)


def expert_run(
    scenario: Scenario, seed: int, plan: Command | str = "oracle"
) -> tuple[list[tuple[float, float, Command]], Outcome | None]:
    """The expert's path [(x_m, y_m, command)] on `plan` (the oracle's sides unless a Command
    is given); rendered tiny, poses matter."""
    with HallwaySim(scenario, seed=seed, width=32, height=16) as sim:
        sim.reset()
        expert = Expert(sim, plan=plan)
        path = [(*sim.pose[:2], sim.oracle_command())]
        while True:
            steering, throttle, label = expert.act()
            result = sim.step(steering, throttle)
            path.append((*sim.pose[:2], label))
            if result.done:
                return path, result.outcome
