"""The expert: reliable on the training scenes (with collection noise), and consistent with the
oracle on every built-in scenario."""

from __future__ import annotations

import pytest

from phone_side.lab.sim.collect import NoiseProcess, SteeringNoise
from phone_side.lab.sim.expert import Expert, keep_centre
from phone_side.lab.sim.hallway_sim import HallwaySim
from phone_side.lab.sim.scenario import builtin_scenarios
from shared import Command


def _run(
    sim: HallwaySim, plan: Command | str, seed: int, noise: float
) -> tuple[bool, list[tuple[float, float, float]]]:
    sim.reset(seed)
    expert = Expert(sim, plan=plan)
    nudge = NoiseProcess(SteeringNoise(scale=noise), sim.dt_s, seed)
    poses: list[tuple[float, float, float]] = []
    while True:
        steering, throttle, _ = expert.act()
        result = sim.step(max(-1.0, min(1.0, steering + nudge())), throttle)
        poses.append(sim.pose)
        if result.done:
            assert result.outcome is not None
            return result.outcome.success, poses


@pytest.mark.parametrize(
    ("scenario", "plan"),
    [("S010", Command.LEFT), ("S010", Command.RIGHT), ("empty", Command.MIDDLE)],
)
def test_expert_succeeds_on_training_scenes(scenario: str, plan: Command) -> None:
    with HallwaySim(scenario, width=32, height=16) as sim:
        wins = sum(_run(sim, plan, seed, noise=1.0)[0] for seed in range(20))
    assert wins >= 19


def test_s010_left_passes_left_and_returns_to_the_centre() -> None:
    with HallwaySim("S010", width=32, height=16) as sim:
        ok, poses = _run(sim, Command.LEFT, seed=0, noise=0.0)
    assert ok
    cone_x = sim.scenario.obstacles[0].x_m
    assert min(y for x, y, _ in poses if abs(x - cone_x) < 0.2) > 0.35
    assert abs(poses[-1][1]) < 0.15


@pytest.mark.parametrize("scenario", builtin_scenarios())
def test_oracle_following_expert_succeeds_everywhere(scenario: str) -> None:
    with HallwaySim(scenario, width=16, height=16) as sim:
        for seed in range(3):
            ok, _ = _run(sim, "oracle", seed, noise=0.0)
            assert ok, f"{scenario} seed {seed}"


def test_plan_per_group_must_match_the_groups() -> None:
    with HallwaySim("zigzag", width=16, height=16) as sim:
        sim.reset()
        Expert(sim, plan=[Command.RIGHT, Command.LEFT])
        with pytest.raises(ValueError, match="one Command per blocking group"):
            Expert(sim, plan=[Command.RIGHT])


def test_keep_centre_is_the_experts_middle_in_a_straight_hall() -> None:
    """What training teaches V's MIDDLE row on every frame is what the expert does told MIDDLE,
    read from the frame's geometry alone."""
    with HallwaySim("empty", seed=0, width=32, height=16) as sim:
        sim.reset(3)
        expert = Expert(sim, plan=Command.MIDDLE)
        for _ in range(40):
            steering, throttle, _ = expert.act()
            offset_m, yaw, _, _ = sim.geometry()
            assert keep_centre(offset_m, yaw) == pytest.approx((steering, throttle), abs=1e-9)
            sim.step(steering + 0.3, throttle)  # off the expert's line, to see it come back


def test_keep_centre_steers_back_to_the_centre_line() -> None:
    assert keep_centre(0.0, 0.0) == (0.0, 0.7)
    right, left = keep_centre(-0.8, -0.35)[0], keep_centre(0.8, 0.35)[0]
    assert right < -0.5 and left == pytest.approx(-right)  # right of the line: turn left
    assert keep_centre(0.0, 0.3)[0] > 0  # on the line heading left: turn right
