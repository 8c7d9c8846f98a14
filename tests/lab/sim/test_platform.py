"""The simulator platform: stepping on apply, newest image stamped on the car clock, episode
ends; and the loop driven by tick() on simulation time, as an evaluation drives it."""

from __future__ import annotations

import pytest

from phone_side.car.control_loop import ControlLoop
from phone_side.car.settings import DriveSettings
from phone_side.lab.sim.platform import PathOdometer, SimPlatform
from shared import Frame, ManualClock, Mode
from tests.car.helpers import VEHICLE, FakeLink, FakePolicy, FakeSim


def test_sim_platform_steps_on_apply_and_stamps_on_the_car_clock() -> None:
    clock = ManualClock(5_000)
    sim = FakeSim(steps_to_goal=3)
    platform = SimPlatform(sim, clock)
    platform.reset(7)
    first = platform.camera.latest()
    assert first is not None and first.t_capture_ns == 5_000 and first.index == 0
    assert first.meta == {"scenario": "fake", "x_m": 0.5, "steps": 0}
    assert type(first.meta["x_m"]) is float  # plain Python, as the wire requires
    clock.advance_ns(1_000)
    platform.actuator.apply(0.1, 0.5)
    frame = platform.camera.latest()
    assert frame is not None and frame.index == 1 and frame.t_capture_ns == 6_000
    assert int(frame.image_rgb[0, 0, 0]) == 1
    platform.actuator.apply(0.1, 0.5)
    platform.actuator.apply(0.1, 0.5)
    assert platform.done and platform.outcome is not None
    assert platform.outcome.kind == "success"
    platform.actuator.apply(0.1, 0.5)  # after the end: ignored until the next reset
    assert sim.steps == 3 and sim.seeds == [7]


def test_evaluation_style_ticks_on_simulation_time() -> None:
    """tick() with a ManualClock advanced by the driver: no sleeping, sim time only."""
    clock = ManualClock()
    sim = FakeSim(steps_to_goal=20)
    platform = SimPlatform(sim, clock)
    link = FakeLink()
    loop = ControlLoop(
        DriveSettings(advise_hz=10.0, idle_advise_hz=10.0, inflight=3),  # no class head
        vehicle=VEHICLE,
        camera=platform.camera,
        actuator=platform.actuator,
        policy=FakePolicy(),
        clock=clock,
        link=link,
    )
    platform.reset(0)
    ticks = 0
    while not platform.done:
        loop.tick()
        clock.advance_s(1 / 30)
        ticks += 1
    assert ticks == 20 and loop.ticks_by_mode[Mode.FALLBACK] == 20
    # Inflight 3 and nobody answers: sent at t = 0, 0.1, 0.2 s, each the image rendered by the
    # previous tick's step (a camera's one-tick latency).
    assert len(link.frames) == 3
    captured_ms = [job.t_capture_ns / 1e6 for job in link.frames]
    assert captured_ms == pytest.approx([0.0, 2000 / 30, 5000 / 30], abs=0.01)
    job = link.frames[0]
    Frame(vehicle=VEHICLE, seq=job.seq, t_capture_ns=job.t_capture_ns, width=320, height=160,
          image=b"jpeg", meta=job.meta)  # fmt: skip


@pytest.mark.parametrize("scenario", ["S010"])
def test_real_simulator_adapter(scenario: str) -> None:
    from phone_side.lab.sim.hallway_sim import HallwaySim
    from phone_side.lab.sim.scenario import load_scenario

    sim = HallwaySim(load_scenario(scenario), seed=0, control_hz=30.0)
    clock = ManualClock()
    platform = SimPlatform(sim, clock)
    try:
        platform.reset(0)
        for _ in range(5):
            clock.advance_s(1 / 30)
            platform.actuator.apply(0.0, 0.5)
        frame = platform.camera.latest()
        assert frame is not None and frame.image_rgb.shape == (160, 320, 3)
        assert frame.meta is not None and frame.meta["scenario"] == scenario
        Frame(vehicle=VEHICLE, seq=1, t_capture_ns=frame.t_capture_ns, width=320, height=160,
              image=b"jpeg", meta=frame.meta)  # fmt: skip
    finally:
        platform.close()


def test_the_simulators_path_counts_no_teleport() -> None:
    odometer = PathOdometer()
    odometer.moved_to((0.0, 0.0, 0.0), teleported=True)
    odometer.moved_to((3.0, 4.0, 0.0))
    odometer.moved_to((100.0, 0.0, 0.0), teleported=True)  # a new episode
    odometer.moved_to((101.0, 0.0, 0.0))
    assert odometer.distance_m() == pytest.approx(6.0)
