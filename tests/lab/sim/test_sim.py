"""HallwaySim: determinism, collisions, outcomes, ground truth, several clients per process."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from phone_side.car.dataset import LAYOUT_CLASSES, LAYOUT_HW
from phone_side.lab.sim.expert import Expert
from phone_side.lab.sim.hallway_sim import HallwaySim, Outcome
from shared import Command, Frame


def _drive(sim: HallwaySim, steering: float, throttle: float, max_steps: int = 2000) -> Outcome:
    for _ in range(max_steps):
        result = sim.step(steering, throttle)
        if result.done:
            assert result.outcome is not None
            return result.outcome
    raise AssertionError("episode did not end")


def _expert_run(sim: HallwaySim, seed: int) -> tuple[list[tuple[float, float, float]], list[bytes]]:
    first = sim.reset(seed)
    expert = Expert(sim, plan=Command.LEFT)
    poses, images = [sim.pose], [first.tobytes()]
    while True:
        steering, throttle, _ = expert.act()
        result = sim.step(steering, throttle)
        poses.append(sim.pose)
        images.append(result.image.tobytes())
        if result.done:
            return poses, images


def test_same_seed_same_trajectory_and_images() -> None:
    with HallwaySim("S010", width=64, height=32) as a, HallwaySim("S010", width=64, height=32) as b:
        run_a, run_b = _expert_run(a, 3), _expert_run(b, 3)
        assert run_a == run_b
        other = _expert_run(a, 4)
        assert other[0][0] != run_a[0][0]  # another seed, another start


def test_reset_without_seed_moves_to_the_next_seed() -> None:
    with HallwaySim("S010", seed=5, width=32, height=16) as sim:
        sim.reset()
        assert sim.seed == 5
        sim.reset()
        assert sim.seed == 6
        sim.reset(seed=5)
        pose = sim.pose
        sim.reset(seed=5)
        assert sim.pose == pose


def test_driving_into_the_cone_is_a_collision_with_that_cone() -> None:
    with HallwaySim("S010", width=32, height=16) as sim:
        sim.reset(seed=0)
        outcome = _drive(sim, 0.0, 0.8)
        assert outcome.kind == "collision" and outcome.detail == "cone_large#0"
        assert 2.0 < outcome.t_s < 5.0
        with pytest.raises(RuntimeError, match="episode is over"):
            sim.step(0.0, 0.5)


@pytest.mark.parametrize("camera", ["sim", "iphone"])
def test_layout_shows_floor_walls_and_the_cone_ahead(camera: str) -> None:
    floor, wall, obstacle = (LAYOUT_CLASSES.index(c) for c in ("floor", "wall", "obstacle"))
    with HallwaySim("S010", camera=camera) as sim:
        sim.reset(seed=0)
        for _ in range(30):  # nearer the cone, straight down the middle
            sim.step(0.0, 0.5)
        layout = sim.layout()
    assert layout.shape == LAYOUT_HW and layout.dtype == np.uint8
    assert (layout[-1] == floor).all() and (layout[0] == wall).all()  # floor below, ceiling
    rows, cols = np.nonzero(layout == obstacle)
    assert len(rows) >= 4 and 10 < cols.mean() < 30  # the cone, near the middle of the view
    assert (layout[:, :3] == wall).any() and (layout[:, -3:] == wall).any()  # both side walls


def test_driving_past_the_cone_succeeds() -> None:
    with HallwaySim("S010", width=32, height=16) as sim:
        sim.reset(seed=0)
        expert = Expert(sim, plan=Command.RIGHT)
        while True:
            steering, throttle, label = expert.act()
            assert label is Command.RIGHT
            result = sim.step(steering, throttle)
            if result.done:
                break
        assert result.outcome is not None and result.outcome.kind == "success"
        assert result.t_s == pytest.approx(sim.t_s)


def test_walls_timeout_and_off_course() -> None:
    with HallwaySim("empty", width=32, height=16) as sim:
        sim.reset(seed=0)
        assert _drive(sim, -1.0, 0.5).kind == "off_course"  # full lock turns it round in 2.4 m
        sim.reset(seed=0)
        hit = _drive(sim, 0.6, 0.5)
        assert hit.kind == "collision" and hit.detail == "wall_right"
        sim.reset(seed=0)
        stopped = _drive(sim, 0.0, 0.0, max_steps=100_000)
        assert stopped.kind == "timeout"
        assert stopped.t_s == pytest.approx(sim.scenario.timeout_s, abs=sim.dt_s)


def test_step_advances_simulation_time_only() -> None:
    with HallwaySim("S010", width=32, height=16, control_hz=20.0) as sim:
        with pytest.raises(RuntimeError, match="before reset"):
            sim.step(0.0, 0.5)
        image = sim.reset()
        assert image.shape == (16, 32, 3) and image.dtype == np.uint8
        for _ in range(10):
            sim.step(0.0, 0.5)
        assert sim.t_s == pytest.approx(0.5)
        assert sim.pose[0] == pytest.approx(sim.scenario.start.x_m + 0.25, abs=0.11)
        with pytest.raises(ValueError, match="finite"):
            sim.step(float("nan"), 0.5)


def test_frame_meta_is_small_and_passes_the_wire_check() -> None:
    with HallwaySim("zigzag", width=32, height=16) as sim:
        sim.reset(seed=1)
        sim.step(0.2, 0.5)
        meta = sim.frame_meta()
        assert meta["scenario"] == "zigzag" and meta["oracle"] == "RIGHT"
        assert {"t_sim_s", "x_m", "y_m"} <= set(meta)
        assert msgpack.unpackb(msgpack.packb(meta)) == meta
        frame = Frame(vehicle="c", seq=0, t_capture_ns=0, width=1, height=1, image=b"x", meta=meta)
        assert frame.meta == meta


def test_images_show_the_scene_and_lighting_changes_them() -> None:
    images = {}
    for lighting in ("normal", "dim", "backlight"):
        with HallwaySim("S010", width=96, height=48, lighting=lighting) as sim:
            images[lighting] = sim.reset(seed=0).astype(np.float32)
    normal = images["normal"]
    orange = (normal[..., 0] > 180) & (normal[..., 1] < 150) & (normal[..., 2] < 80)
    assert orange.sum() > 10  # the cone is visible
    assert images["dim"].mean() < 0.7 * normal.mean()

    def bright(image: np.ndarray) -> float:  # share of near-white pixels: glow, floor streak
        return float((image.min(axis=2) > 220).mean())

    assert bright(images["backlight"]) > 10 * bright(normal) + 0.01
