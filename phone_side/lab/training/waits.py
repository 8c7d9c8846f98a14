"""Wait frames: what the car sees while it waits for slow advice, recorded for training.

The DAgger rounds tell the policy its route's side at every frame, so it never waits there.
A car advised seconds late creeps on V's MIDDLE row until the answer comes, often just past a
swerve, off the centre line and heading away from it (docs/car.md): states no route holds.
Here the policy drives courses through the car's own control loop, advised by the oracle
`latency_s` late in simulation time, and every frame on which the car waited is written with
the expert's label and the simulator's geometry and layout. Training teaches V's MIDDLE row
the expert's way back to the centre line on them, and nothing of the paper's loss
(`TrainConfig.centre_weight`; docs/policy.md, "Waiting in the data").
"""

from __future__ import annotations

import contextlib
import multiprocessing
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the simulator and the car's loop load only where a course is driven
    from phone_side.car.control_loop import TickReport
    from phone_side.car.dataset import RouteWriter
    from phone_side.lab.evaluation.trial import Driver

ORACLE = "oracle"


@dataclass
class WaitSummary:
    written: int = 0  # wait routes
    skipped: int = 0  # courses driven before
    frames: int = 0
    seconds: float = 0.0


def collect_waits(
    out: Path,
    courses: Sequence[str],
    policy: str,
    latency_s: float,
    control_hz: float,
    seed: int = 0,
    workers: int = 1,
) -> WaitSummary:
    """Drive each course once with `policy` (seed + its index), the oracle answering
    `latency_s` late, and write its wait frames at `control_hz` into `out`: a route per run of
    one label, `slowNNN_COURSE.RR` (RR counts runs of label and waiting alike). A course done
    before (its `.done` mark in `out`) is skipped."""
    from phone_side.lab.evaluation.server_process import (
        ServerProcess,
        eval_advisor_args,
        free_local_endpoint,
    )

    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    todo = [(i, c) for i, c in enumerate(courses) if not _done_mark(out, i, c).exists()]
    summary = WaitSummary(skipped=len(courses) - len(todo))
    if todo:
        endpoint = free_local_endpoint()
        with ServerProcess(eval_advisor_args(ORACLE, endpoint)):
            job = _Job(out, policy, latency_s, control_hz, seed, endpoint)
            n = max(1, min(workers, len(todo)))
            parts = [todo[w::n] for w in range(n)]
            if len(parts) == 1:
                done = [job(parts[0])]
            else:
                with multiprocessing.get_context("spawn").Pool(len(parts)) as pool:
                    done = pool.map(job, parts)
        for part in done:
            summary.written += part.written
            summary.frames += part.frames
    summary.seconds = time.monotonic() - t0
    return summary


def _done_mark(out: Path, index: int, course: str) -> Path:
    return out / f"slow{index:03d}_{Path(course).stem}.done"


@dataclass(frozen=True)
class _Job:
    """Drives a list of (index, course) in one process (picklable, for spawned workers)."""

    out: Path
    policy: str
    latency_s: float
    control_hz: float
    seed: int
    endpoint: str

    def __call__(self, courses: list[tuple[int, str]]) -> WaitSummary:
        from phone_side.car.settings import DriveSettings
        from phone_side.lab.evaluation.server_process import eval_prefix
        from phone_side.lab.evaluation.settings import TrialSettings
        from phone_side.lab.evaluation.trial import Driver
        from shared import SessionConfig, open_session

        summary = WaitSummary()
        config = SessionConfig(mode="peer", listen=("tcp/127.0.0.1:0",), connect=(self.endpoint,))
        with open_session(config) as session:
            for index, course in courses:
                settings = TrialSettings(
                    course, advisor="server", latency_s=self.latency_s,
                    key_prefix=eval_prefix(ORACLE), driving=DriveSettings(policy=self.policy),
                )  # fmt: skip
                stem = _done_mark(self.out, index, course).stem
                for stale in self.out.glob(f"{stem}.*/"):  # an interrupted drive's runs
                    shutil.rmtree(stale)
                seed = self.seed + index
                with Driver(settings, vehicle=f"waits-{index}", session=session) as driver:
                    recorder = _WaitRecorder(self.out, driver, stem, seed, self.control_hz)
                    with recorder:
                        driver.run(seed, recorder.tick, recorder.before_tick)
                summary.written += recorder.routes
                summary.frames += recorder.frames
                _done_mark(self.out, index, course).touch()
        return summary


class _WaitRecorder:
    """Writes the frames a Driver's episode waited on: before each tick it notes the frame and
    the expert's label, action, geometry and layout there; after it, whether the car waited."""

    def __init__(self, out: Path, driver: Driver, stem: str, seed: int, control_hz: float) -> None:
        from phone_side.lab.sim.expert import Expert
        from phone_side.lab.sim.hallway_sim import HallwaySim

        sim = driver.platform.sim
        assert isinstance(sim, HallwaySim)
        self.out, self.driver, self.sim, self.stem = out, driver, sim, stem
        self.expert = Expert(sim, plan="oracle")
        self.every = max(1, round(driver.settings.driving.rate_hz / control_hz))
        self.extra = {"scenario": sim.scenario.name, "seed": seed, "side": "course",
                      "driver": "policy", "latency_s": driver.settings.latency_s,
                      "waiting": True}  # fmt: skip
        self.ticks = self.runs = self.routes = self.frames = 0
        self._run_key: tuple[Any, bool] | None = None
        self._noted: tuple[Any, ...] | None = None
        self._stack = contextlib.ExitStack()
        self._writer: RouteWriter | None = None

    def before_tick(self) -> None:
        steering, throttle, label = self.expert.act()
        frame = self.driver.platform.camera.latest()
        self._noted = (frame, steering, throttle, label, self.sim.geometry(), self.sim.layout())

    def tick(self, report: TickReport) -> None:
        from phone_side.car.dataset import RouteWriter

        assert self._noted is not None
        frame, steering, throttle, label, geometry, layout = self._noted
        record, self.ticks = self.ticks % self.every == 0, self.ticks + 1
        if not record or frame is None:
            return
        key = (label, report.decision.waiting)
        if key != self._run_key:  # a new run of label and waiting
            self._close_run()
            self._run_key, self.runs = key, self.runs + 1
            if report.decision.waiting:
                self._writer = self._stack.enter_context(RouteWriter(
                    self.out, f"{self.stem}.{self.runs - 1:02d}", label=label, source="sim",
                    camera_profile=self.sim.camera_rig, extra=self.extra,
                ))  # fmt: skip
        if self._writer is not None:
            self._writer.add(
                frame.image_rgb, frame.t_capture_ns, steering, throttle, geometry, layout
            )

    def _close_run(self) -> None:
        if self._writer is not None:
            self.frames += self._writer.frames
            self.routes += 1
            self._writer = None
        self._stack.close()

    def __enter__(self) -> _WaitRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self._close_run()
