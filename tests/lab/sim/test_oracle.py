"""The oracle's geometry: groups, gaps and the side with the larger free space."""

from __future__ import annotations

import math

import pytest

from phone_side.lab.sim.car import CAR
from phone_side.lab.sim.motion import pose_at
from phone_side.lab.sim.oracle import (
    HORIZON_M,
    LOOKAHEAD_M,
    command_at,
    geometry_at,
    obstacle_groups,
    span_at,
    then_at,
)
from phone_side.lab.sim.scenario import load_scenario
from shared import Command


@pytest.mark.parametrize(
    ("name", "sides"),
    [
        ("S010", [Command.RIGHT]),
        ("S110", [Command.RIGHT]),
        ("S011", [Command.LEFT]),
        ("empty", []),
        ("zigzag", [Command.RIGHT, Command.LEFT]),
        ("moving-car", [Command.RIGHT]),
        ("moving-ped", [Command.LEFT]),
        ("moving-car-ped", [Command.RIGHT, Command.LEFT]),
    ],
)
def test_each_blocking_group_gets_the_wider_side(name: str, sides: list[Command]) -> None:
    groups = obstacle_groups(load_scenario(name))
    assert [g.side for g in groups if g.blocking] == sides


def test_s010_is_a_tie_and_ties_go_right() -> None:
    (group,) = obstacle_groups(load_scenario("S010"))
    assert group.left is not None and group.right is not None
    assert math.isclose(group.left.width_m, group.right.width_m)
    assert group.side is Command.RIGHT


def test_zigzag_distractors_do_not_count() -> None:
    groups = obstacle_groups(load_scenario("zigzag"))
    distractors = [g for g in groups if not g.blocking]
    assert distractors and all(g.side is Command.MIDDLE for g in distractors)


def test_command_along_zigzag() -> None:
    groups = obstacle_groups(load_scenario("zigzag"))
    # nothing within the look-ahead at first, then the first group, then the second, then none
    assert command_at(groups, -1.0) is Command.MIDDLE
    assert command_at(groups, 1.0) is Command.RIGHT
    assert command_at(groups, 3.8) is Command.RIGHT
    assert command_at(groups, 5.0) is Command.LEFT
    assert command_at(groups, 9.5) is Command.MIDDLE


def test_geometry_along_zigzag() -> None:
    scenario = load_scenario("zigzag")
    groups, hallway = obstacle_groups(scenario), scenario.hallway
    first, second = (g for g in groups if g.blocking)
    # 1 m before the first group, 0.2 m right of the centre line, turned a little left
    offset, yaw, ahead, across = geometry_at(groups, hallway, (first.x_min_m - 1.0, -0.2, 0.1))
    assert (offset, yaw) == pytest.approx((-0.2, 0.1)) and ahead == pytest.approx(1.0)
    assert across > 0.2  # the first group blocks the left: it lies left of the car
    # beside it the distance is 0; past it the second group (on the right) is next
    assert geometry_at(groups, hallway, (first.x_max_m - 0.01, 0.0, 0.0))[2] == 0.0
    past = geometry_at(groups, hallway, (first.x_max_m + 0.1, 0.0, 2 * math.pi))
    assert past[1] == pytest.approx(0.0, abs=1e-9)
    assert past[2] == pytest.approx(min(LOOKAHEAD_M, second.x_min_m - first.x_max_m - 0.1))
    assert geometry_at(groups, hallway, (second.x_min_m - 2.0, 0.0, 0.0))[3] < -0.2
    # past the last group: nothing ahead
    assert geometry_at(groups, hallway, (second.x_max_m + 1.0, 0.0, 0.0))[2:] == (LOOKAHEAD_M, 0.0)


def test_span_is_how_far_the_command_holds() -> None:
    scenario = load_scenario("zigzag")
    groups, end_m = obstacle_groups(scenario), scenario.hallway.length_m
    for x_m in (-1.0, 1.0, 3.8, 5.0, 9.5, 12.0):
        span_m = span_at(groups, x_m, end_m)
        assert span_m >= 0
        assert command_at(groups, x_m + max(0.0, span_m - 0.01)) is command_at(groups, x_m)
        if x_m + span_m < end_m:
            assert command_at(groups, x_m + span_m + 0.01) is not command_at(groups, x_m)
    assert span_at(groups, 12.0, end_m) == pytest.approx(end_m - 12.0)  # MIDDLE to the end


def test_then_names_the_next_decision_once_the_camera_could_see_it() -> None:
    scenario = load_scenario("zigzag")  # RIGHT of the group at 3.45-4.04, LEFT of 8.25-8.65
    groups, end_m = obstacle_groups(scenario), scenario.hallway.length_m
    assert then_at(groups, 0.3, end_m) is None, "the second group is beyond the horizon"
    assert groups[2].x_min_m - (2.5 + CAR.half_length_m) < HORIZON_M
    then = then_at(groups, 2.5, end_m)
    assert then is not None and then[0] is Command.LEFT
    span_m = span_at(groups, 2.5, end_m)
    assert command_at(groups, 2.5 + then[1] - 0.01) is Command.LEFT
    assert command_at(groups, 2.5 + then[1] + 0.01) is Command.MIDDLE
    assert then[1] > span_m
    after_last = then_at(groups, 6.0, end_m)  # LEFT now, then MIDDLE to the hall's end
    assert after_last is not None and after_last[0] is Command.MIDDLE
    assert after_last[1] == pytest.approx(end_m - 6.0)
    assert then_at(groups, 9.5, end_m) is None, "MIDDLE to the end: nothing follows"


def test_motion_scripts() -> None:
    ped = next(o for o in load_scenario("moving-ped").obstacles if o.motion)
    x0, y0, _ = pose_at(ped, 0.0)
    assert (x0, y0) == (ped.x_m, ped.y_m)
    assert ped.motion is not None
    (wx, wy) = ped.motion.waypoints[-1]
    leg_s = math.dist((ped.x_m, ped.y_m), (wx, wy)) / ped.motion.speed_mps
    x1, y1, _ = pose_at(ped, leg_s)
    assert math.isclose(x1, wx) and math.isclose(y1, wy)
    x2, y2, _ = pose_at(ped, 2 * leg_s)  # pingpong: back at the start
    assert math.isclose(x2, ped.x_m) and math.isclose(y2, ped.y_m, abs_tol=1e-9)
