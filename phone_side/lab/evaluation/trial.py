"""One evaluation worker's car: simulator, policy, control loop and advisor link, reused across
episodes; each episode runs in simulation time as fast as the machine allows."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

import zenoh

from phone_side.car.control_loop import ControlLoop, TickReport
from phone_side.lab.evaluation.latency import LatencyGate
from phone_side.lab.evaluation.link import EvalLink, FixedAdvice
from phone_side.lab.evaluation.settings import TrialSettings
from phone_side.lab.evaluation.stats import TrialResult
from phone_side.lab.sim.platform import SimPlatform
from shared import Command, Keys, ManualClock, Mode


class Driver:
    """Drives episodes of one scenario with one advisor setting.

    The clock and the frame sequence keep increasing across episodes, so a late answer from an
    earlier episode can never be mistaken for an answer to a frame of this one.
    """

    def __init__(
        self,
        settings: TrialSettings,
        *,
        vehicle: str,
        session: zenoh.Session | None = None,
        connect_timeout_s: float = 15.0,
    ) -> None:
        from phone_side.car.policy.load import load_car_policy
        from phone_side.lab.sim.camera import rig_for_profile
        from phone_side.lab.sim.hallway_sim import HallwaySim
        from phone_side.lab.sim.scenario import load_scenario

        if settings.advisor == "server" and session is None:
            raise ValueError("an advised trial needs a zenoh session")
        self.settings = settings
        self.clock = ManualClock()
        driving = settings.driving
        self.tick_ns = round(1e9 / driving.rate_hz)
        self.paced = settings.latency_source == "paced"
        scenario = load_scenario(settings.scenario)
        self.scenario = scenario
        self.max_ticks = int((scenario.timeout_s + 1.0) * driving.rate_hz)
        policy = load_car_policy(driving)
        rig = rig_for_profile(policy.profile.name)  # the camera the policy was trained for
        sim = HallwaySim(scenario, control_hz=driving.rate_hz, camera=rig)
        self.platform = SimPlatform(sim, self.clock)
        self.gate: LatencyGate | None = None
        self.link: EvalLink | FixedAdvice | None = None
        if settings.advisor == "fixed":
            if settings.fixed_command is None:
                raise ValueError("the fixed advisor needs a command")
            self.link = FixedAdvice(vehicle, Command(settings.fixed_command))
        elif settings.advisor == "server":
            assert session is not None
            self.gate = LatencyGate(
                settings.latency_s,
                latency_p90_s=settings.latency_p90_s,
                measured=settings.latency_source == "measured",
                paced=self.paced,
                error_rate=settings.error_rate,
                error_run_s=settings.error_run_s,
            )
            eval_link = EvalLink(
                session, vehicle, self.gate, self.clock,
                keys=Keys(settings.key_prefix), jpeg_quality=driving.jpeg_quality,
            )  # fmt: skip
            self.link = eval_link
            wait_for(lambda: eval_link.matched, connect_timeout_s,
                     "no advisor subscribes to this car's frames")  # fmt: skip
        self.loop = ControlLoop(
            driving if self.link is not None else replace(driving, advise_hz=0.0),
            vehicle=vehicle,
            camera=self.platform.camera,
            actuator=self.platform.actuator,
            policy=policy,
            clock=self.clock,
            link=self.link,
            odometer=self.platform.odometer,
            stepped=True,
        )

    def run(
        self,
        seed: int,
        on_tick: Callable[[TickReport], None] | None = None,
        before_tick: Callable[[], None] | None = None,
    ) -> TrialResult:
        """One episode from `seed`; `on_tick` sees every tick (a live view, `--rerun`), and
        `before_tick` is called before each, while the simulator is where the tick's frame was
        taken (the wait rounds label that state)."""
        self.platform.reset(seed)
        self.loop.reset()
        if self.gate is not None:
            self.gate.clear(seed)
        ticks = advised = 0
        frames_before = self.loop.frames_offered
        answers_before = self.gate.delivered if self.gate is not None else 0
        ages: list[float] = []
        t_start_ns = self.clock.now_ns()
        wall_start_ns = time.monotonic_ns()
        while not self.platform.done and ticks < self.max_ticks:
            if before_tick is not None:
                before_tick()
            report = self.loop.tick()
            ticks += 1
            if report.decision.mode is Mode.ADVISED:
                advised += 1
                if report.instruction_age_s is not None:
                    ages.append(round(report.instruction_age_s, 4))
            if on_tick is not None:
                on_tick(report)
            self.clock.advance_ns(self.tick_ns)
            if self.paced:  # never ahead of the wall clock (a slow machine falls behind it)
                ahead_ns = self.clock.now_ns() - t_start_ns - (time.monotonic_ns() - wall_start_ns)
                if ahead_ns > 0:
                    time.sleep(ahead_ns / 1e9)
        outcome = self.platform.outcome
        return TrialResult(
            seed=seed,
            outcome=outcome.kind if outcome is not None else "timeout",
            detail=outcome.detail if outcome is not None and outcome.kind == "collision" else "",
            time_s=outcome.t_s if outcome is not None else (self.clock.now_ns() - t_start_ns) / 1e9,
            ticks=ticks,
            advised_ticks=advised,
            instruction_ages_s=tuple(ages),
            frames_sent=self.loop.frames_offered - frames_before,
            frames_answered=self.gate.delivered - answers_before if self.gate else None,
            wall_s=round((time.monotonic_ns() - wall_start_ns) / 1e9, 3),
        )

    def close(self) -> None:
        if self.link is not None:
            self.link.close()
        self.platform.close()

    def __enter__(self) -> Driver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def wait_for(predicate: Callable[[], bool], timeout_s: float, message: str) -> None:
    """Poll until `predicate` holds; TimeoutError naming `message` after `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(f"{message} within {timeout_s:.0f} s")
        time.sleep(0.02)
