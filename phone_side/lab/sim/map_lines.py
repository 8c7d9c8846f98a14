"""The scenario from above as coloured polylines: one geometry for the map of the snapshot and
the demo (matplotlib, `snapshot.draw_map`) and for the live view's map (Rerun, `--rerun`)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from phone_side.lab.sim.scenario import Obstacle, Scenario

LineKind = Literal["wall", "door", "track", "obstacle", "goal"]  # track: a moving one's path
GOAL_COLOR = (0.16, 0.63, 0.16)


@dataclass(frozen=True, slots=True)
class MapLine:
    kind: LineKind
    points: list[tuple[float, float]]  # (x, y) m in the hallway frame; an outline is closed
    color: tuple[float, float, float]  # RGB in [0, 1]


def scenario_lines(scenario: Scenario) -> list[MapLine]:
    """Walls (with the steps between sections), doors, each obstacle's outline where it starts
    and a moving one's track, and the goal line across the hallway."""
    hallway = scenario.hallway
    black = (0.0, 0.0, 0.0)
    lines: list[MapLine] = []
    ends = hallway.section_ends_m()
    for section, x0, x1 in ends:
        for y in (section.left_y_m, section.right_y_m):
            lines.append(MapLine("wall", [(x0, y), (x1, y)], black))
    for (a, _, x_s), (b, _, _) in itertools.pairwise(ends):
        for ya, yb in ((a.left_y_m, b.left_y_m), (a.right_y_m, b.right_y_m)):
            lines.append(MapLine("wall", [(x_s, ya), (x_s, yb)], black))
    for door in hallway.doors:
        section = hallway.section_at(door.x_m)
        y = section.left_y_m if door.side == "left" else section.right_y_m
        span = [(door.x_m - door.width_m / 2, y), (door.x_m + door.width_m / 2, y)]
        lines.append(MapLine("door", span, _rgb(door.color)))
    for o in scenario.obstacles:
        if o.motion is not None:
            lines.append(MapLine("track", [(o.x_m, o.y_m), *o.motion.waypoints], _rgb(o.color)))
        lines.append(MapLine("obstacle", _outline(o), _rgb(o.color)))
    right_y, left_y = hallway.walls_over(scenario.goal_x_m, scenario.goal_x_m)
    goal = [(scenario.goal_x_m, right_y), (scenario.goal_x_m, left_y)]
    lines.append(MapLine("goal", goal, GOAL_COLOR))
    return lines


def _rgb(color: Sequence[float]) -> tuple[float, float, float]:
    red, green, blue = (min(1.0, max(0.0, float(c))) for c in color[:3])
    return red, green, blue


def _outline(o: Obstacle) -> list[tuple[float, float]]:
    """A round obstacle's circle (24 sides) or a box's rotated rectangle, closed."""
    if o.shape == "round":
        steps = [2 * math.pi * i / 24 for i in range(25)]
        return [(o.x_m + o.radius_m * math.cos(a), o.y_m + o.radius_m * math.sin(a)) for a in steps]
    cos, sin = math.cos(math.radians(o.yaw_deg)), math.sin(math.radians(o.yaw_deg))
    half_l, half_w = o.length_m / 2, o.width_m / 2
    corners = ((half_l, half_w), (half_l, -half_w), (-half_l, -half_w), (-half_l, half_w))
    points = [(o.x_m + cos * u - sin * v, o.y_m + sin * u + cos * v) for u, v in corners]
    return [*points, points[0]]


def rerun_map(
    scenario: Scenario,
) -> tuple[list[list[tuple[float, float]]], list[tuple[int, int, int]]]:
    """The lines as the live view takes them (`RerunView.log_map`): points, and 0-255 RGB."""
    lines = scenario_lines(scenario)
    colors = [(round(255 * line.color[0]), round(255 * line.color[1]), round(255 * line.color[2]))
              for line in lines]  # fmt: skip
    return [line.points for line in lines], colors
