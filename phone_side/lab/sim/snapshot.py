"""A picture of a scenario: what the car's camera sees at the start, and a top-down map.

The map shows walls, doors, obstacles (moving ones with their path), the start pose, the goal
line, each blocking group with the oracle's side, and the path of the oracle-following expert
coloured by the instruction in force, so a person can check a scenario at a glance.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon, Rectangle

from phone_side.lab.sim.car import CAR
from phone_side.lab.sim.expert import expert_run
from phone_side.lab.sim.hallway_sim import HallwaySim, Outcome
from phone_side.lab.sim.map_lines import scenario_lines
from phone_side.lab.sim.oracle import Group
from phone_side.lab.sim.scenario import Scenario
from shared import Command

_SIDE_COLORS = {Command.LEFT: "tab:blue", Command.MIDDLE: "tab:gray", Command.RIGHT: "tab:red"}
_LINE_STYLES: dict[str, dict[str, Any]] = {
    "wall": {"lw": 2.5},
    "door": {"lw": 6, "solid_capstyle": "butt"},
    "track": {"lw": 1.5, "ls": "--"},
}


def snapshot(
    scenario: Scenario | str,
    out: Path,
    seed: int = 0,
    lighting: str | None = None,
    camera: str = "sim",
) -> Outcome | None:
    """Write the PNG; returns the expert's outcome (drawn in the title)."""
    with HallwaySim(scenario, seed=seed, lighting=lighting, camera=camera) as sim:
        image = sim.reset()
        scenario, pose, groups, lighting = sim.scenario, sim.pose, sim.groups, sim.lighting
    path, outcome = expert_run(scenario, seed)
    fig = plt.figure(figsize=(11, 8.5))
    top = fig.add_axes((0.2, 0.52, 0.6, 0.42))
    top.imshow(image)
    top.set_title(f"{scenario.name}: camera at the start (seed {seed}, {lighting} light)")
    top.axis("off")
    ax = fig.add_axes((0.06, 0.06, 0.9, 0.4))
    draw_map(ax, scenario, groups, path, pose)
    result = "no result" if outcome is None else f"{outcome.kind} in {outcome.t_s:.1f} s"
    ax.set_title(
        f"top-down map; line: oracle-following expert (blue LEFT, grey MIDDLE, red RIGHT): {result}"
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return outcome


def draw_map(
    ax: Axes,
    scenario: Scenario,
    groups: Sequence[Group],
    path: Sequence[tuple[float, float, Command]],
    pose: tuple[float, float, float],
) -> None:
    """Top-down map: walls, doors, obstacles (moving ones with their path), each blocking
    group with the oracle's side, `path` coloured by command, the car at `pose`, the goal."""
    hallway = scenario.hallway
    for line in scenario_lines(scenario):
        xs, ys = zip(*line.points, strict=True)
        if line.kind == "obstacle":
            ax.fill(xs, ys, color=line.color, ec="black", lw=0.5)
        elif line.kind != "goal":  # the goal: a line across the whole plot, below
            ax.plot(xs, ys, color=line.color, **_LINE_STYLES[line.kind])
    for g in groups:
        if not g.blocking:
            continue
        lo = min(m.y_min_m for m in g.members)
        hi = max(m.y_max_m for m in g.members)
        ax.add_patch(
            Rectangle(
                (g.x_min_m, lo), g.x_max_m - g.x_min_m, hi - lo, fill=False, ls=":", ec="black"
            )
        )
        ax.text(
            (g.x_min_m + g.x_max_m) / 2,
            hallway.walls_over(g.x_min_m, g.x_max_m)[1] - 0.08,
            f"oracle: {g.side.value}",
            ha="center",
            va="top",
            fontsize=9,
        )
    for (x0, y0, c), (x1, y1, _) in itertools.pairwise(path):
        ax.plot([x0, x1], [y0, y1], color=_SIDE_COLORS[c], lw=1.8)
    used = {c for _, _, c in path}
    if used:
        legend = [
            Line2D([], [], color=_SIDE_COLORS[c], lw=1.8, label=f"driving {c.value}")
            for c in Command
            if c in used
        ]
        ax.legend(
            handles=legend, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8,
            title="path", title_fontsize=8,
        )  # fmt: skip
    x, y, yaw = pose
    ax.add_patch(Polygon(_car_corners(x, y, yaw), closed=True, color="black"))
    ax.axvline(scenario.goal_x_m, color="green", ls="--")
    ax.text(scenario.goal_x_m, hallway.sections[0].right_y_m - 0.35, "goal", color="green")
    ax.set_aspect("equal")
    ax.set_xlim(-0.7, hallway.length_m + 0.3)
    ax.set_xlabel("x (m) along the hallway; up on the map = the car's left")
    ax.set_ylabel("y (m)")


def _car_corners(x: float, y: float, yaw: float) -> list[tuple[float, float]]:
    c, s = math.cos(yaw), math.sin(yaw)
    a, b = CAR.length_m / 2, CAR.width_m / 2
    pts = [(a, b), (a, -b), (-a, -b), (-a, b)]
    return [(x + c * a - s * b, y + s * a + c * b) for a, b in pts]
