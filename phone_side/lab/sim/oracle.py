"""The ground-truth advisor: which side of the next obstacle group has the larger free gap.

Pure geometry on the scenario (no rendering), shared by the oracle advisor (via frame meta) and
the expert driver, so the instruction and the demonstrated manoeuvre can never disagree.

Definitions (all in the hallway frame, y positive = left):
- footprint: an obstacle's axis-aligned box; a moving obstacle's box covers its whole scripted
  path, so a group and its answer do not flicker while a pedestrian walks.
- group: footprints chained by less than GROUP_GAP_M along x.
- blocking: some member reaches into the corridor of +-CORRIDOR_HALF_M around the hallway's
  centre line, i.e. driving straight down the middle would hit it or pass too close.
- gaps: the free intervals between the walls (narrowest over the group's x range) and the
  members. LEFT / RIGHT: the widest gap left of / right of the blocking members.
- command at a pose: the side with the wider gap for the first blocking group that is not yet
  passed (car rear beyond its far edge) and whose near edge is within LOOKAHEAD_M of the car's
  front; MIDDLE when there is none. Ties go RIGHT.
- span at a pose: how far down the hallway the car may drive before that command changes (the
  group is passed, or the next one comes within LOOKAHEAD_M), sent as the answer's validity.
- then at a pose: the command after that span and how far it holds, when the group it is about
  lies within HORIZON_M of the car's front (what a camera there could see down the hall), so an
  answer can name the next decision before the car reaches it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from phone_side.lab.sim.car import CAR, CarSpec
from phone_side.lab.sim.motion import swept_points
from phone_side.lab.sim.scenario import Hallway, Obstacle, Scenario
from shared import Command

CORRIDOR_HALF_M = 0.2  # car half width (0.1) plus 0.1 m of margin
GROUP_GAP_M = 0.6
LOOKAHEAD_M = 4.0
PASSED_MARGIN_M = 0.05
HORIZON_M = 6.0
_PAST_M = 1e-6  # a step over the end of a span, into the next one


@dataclass(frozen=True)
class Footprint:
    name: str
    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float


@dataclass(frozen=True)
class Gap:
    y_lo_m: float
    y_hi_m: float

    @property
    def width_m(self) -> float:
        return self.y_hi_m - self.y_lo_m


@dataclass(frozen=True)
class Group:
    """Obstacles the car passes together. left/right: the best gap on that side (None: none)."""

    index: int
    x_min_m: float
    x_max_m: float
    members: tuple[Footprint, ...]
    blocking: bool
    left: Gap | None
    right: Gap | None

    @property
    def side(self) -> Command:
        """The oracle's answer for this group: MIDDLE if it does not block, else the wider side."""
        if not self.blocking:
            return Command.MIDDLE
        left_m = self.left.width_m if self.left else 0.0
        right_m = self.right.width_m if self.right else 0.0
        return Command.LEFT if left_m > right_m else Command.RIGHT

    def gap(self, side: Command) -> Gap | None:
        return self.left if side is Command.LEFT else self.right if side is Command.RIGHT else None


def footprint(obstacle: Obstacle) -> Footprint:
    """Axis-aligned box around the obstacle, swept over its whole path when it moves."""
    if obstacle.shape == "box" and obstacle.motion is None:
        yaw = math.radians(obstacle.yaw_deg)
        c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
        hx = (obstacle.length_m * c + obstacle.width_m * s) / 2
        hy = (obstacle.length_m * s + obstacle.width_m * c) / 2
    else:
        hx = hy = obstacle.radius_m
    points = swept_points(obstacle)
    return Footprint(
        obstacle.name,
        min(p[0] for p in points) - hx,
        max(p[0] for p in points) + hx,
        min(p[1] for p in points) - hy,
        max(p[1] for p in points) + hy,
    )


def obstacle_groups(scenario: Scenario) -> tuple[Group, ...]:
    """All groups of the scenario, ordered by x (blocking or not)."""
    prints = sorted((footprint(o) for o in scenario.obstacles), key=lambda f: f.x_min_m)
    clusters: list[list[Footprint]] = []
    for fp in prints:
        if clusters and fp.x_min_m - max(m.x_max_m for m in clusters[-1]) < GROUP_GAP_M:
            clusters[-1].append(fp)
        else:
            clusters.append([fp])
    return tuple(_group(i, c, scenario.hallway) for i, c in enumerate(clusters))


def _group(index: int, members: list[Footprint], hallway: Hallway) -> Group:
    x_min_m = min(m.x_min_m for m in members)
    x_max_m = max(m.x_max_m for m in members)
    center_m = hallway.center_y_at((x_min_m + x_max_m) / 2)
    blockers = [
        m
        for m in members
        if m.y_max_m > center_m - CORRIDOR_HALF_M and m.y_min_m < center_m + CORRIDOR_HALF_M
    ]
    if not blockers:
        return Group(index, x_min_m, x_max_m, tuple(members), False, None, None)
    right_wall_m, left_wall_m = hallway.walls_over(x_min_m, x_max_m)
    gaps = _free_intervals(right_wall_m, left_wall_m, [(m.y_min_m, m.y_max_m) for m in members])
    block_lo_m = min(m.y_min_m for m in blockers)
    block_hi_m = max(m.y_max_m for m in blockers)
    left = max((g for g in gaps if g.y_lo_m >= block_hi_m), key=lambda g: g.width_m, default=None)
    right = max((g for g in gaps if g.y_hi_m <= block_lo_m), key=lambda g: g.width_m, default=None)
    return Group(index, x_min_m, x_max_m, tuple(members), True, left, right)


def _free_intervals(lo_m: float, hi_m: float, occupied: list[tuple[float, float]]) -> list[Gap]:
    gaps, y_m = [], lo_m
    for a, b in sorted(occupied):
        if a > y_m:
            gaps.append(Gap(y_m, min(a, hi_m)))
        y_m = max(y_m, b)
    if y_m < hi_m:
        gaps.append(Gap(y_m, hi_m))
    return [g for g in gaps if g.width_m > 0.0]


def next_group(groups: tuple[Group, ...], x_m: float, car: CarSpec = CAR) -> Group | None:
    """The first blocking group not yet passed whose near edge is within LOOKAHEAD_M."""
    for g in groups:
        if not g.blocking or x_m - car.half_length_m > g.x_max_m + PASSED_MARGIN_M:
            continue
        return g if g.x_min_m - (x_m + car.half_length_m) < LOOKAHEAD_M else None
    return None


def command_at(groups: tuple[Group, ...], x_m: float, car: CarSpec = CAR) -> Command:
    """The oracle instruction for a car whose centre is at x_m."""
    group = next_group(groups, x_m, car)
    return Command.MIDDLE if group is None else group.side


def span_at(groups: tuple[Group, ...], x_m: float, end_x_m: float, car: CarSpec = CAR) -> float:
    """Metres down the hallway from x_m until `command_at` changes (at most to `end_x_m`)."""
    group = next_group(groups, x_m, car)
    if group is not None:  # holds until the car's rear is past the group
        return max(0.0, group.x_max_m + PASSED_MARGIN_M + car.half_length_m - x_m)
    for g in groups:  # MIDDLE holds until the next blocking group comes within the lookahead
        if g.blocking and g.x_min_m - (x_m + car.half_length_m) >= LOOKAHEAD_M:
            return g.x_min_m - LOOKAHEAD_M - car.half_length_m - x_m
    return max(0.0, end_x_m - x_m)


def then_at(
    groups: tuple[Group, ...], x_m: float, end_x_m: float, car: CarSpec = CAR
) -> tuple[Command, float] | None:
    """The command after `command_at`'s span at x_m, and metres from x_m to where it changes
    in turn; None past `end_x_m` or when its group lies beyond HORIZON_M of the car's front."""
    span = span_at(groups, x_m, end_x_m, car)
    x_next = x_m + span + _PAST_M
    if x_next >= end_x_m:
        return None
    group = next_group(groups, x_next, car)
    if group is not None and group.x_min_m - (x_m + car.half_length_m) > HORIZON_M:
        return None
    command = Command.MIDDLE if group is None else group.side
    return command, span + span_at(groups, x_next, end_x_m, car)


def geometry_at(
    groups: tuple[Group, ...], hallway: Hallway, pose: tuple[float, float, float]
) -> tuple[float, float, float, float]:
    """Where a car at `pose` stands, as `phone_side.car.dataset.GEOMETRY_FIELDS`: its offset
    from the centre line and heading (positive: left), the distance from its centre to the near
    edge of the next blocking group it has not passed (0 beside it, LOOKAHEAD_M at most or when
    there is none) and that group's centre across the hall from the car (0 when out of range)."""
    x_m, y_m, yaw = pose
    dx_m, dy_m = LOOKAHEAD_M, 0.0
    for g in groups:
        if g.blocking and g.x_max_m > x_m:
            dx_m = min(LOOKAHEAD_M, max(0.0, g.x_min_m - x_m))
            if dx_m < LOOKAHEAD_M:
                y_lo = min(m.y_min_m for m in g.members)
                y_hi = max(m.y_max_m for m in g.members)
                dy_m = (y_lo + y_hi) / 2 - y_m
            break
    heading = math.atan2(math.sin(yaw), math.cos(yaw))
    return y_m - hallway.center_y_at(x_m), heading, dx_m, dy_m
