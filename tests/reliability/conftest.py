"""Shared pieces of the reliability tests: a simulated car on its own zenoh peer, tick timing,
and a `codriver-server` process that can be killed, frozen and restarted on one endpoint."""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
import zenoh

from phone_side.car.advisor_link import FrameJob, ZenohLink
from phone_side.car.cameras import CameraFrame
from phone_side.car.control_loop import ControlLoop, TickReport
from phone_side.car.settings import DriveSettings
from phone_side.lab.evaluation.server_process import ServerProcess, free_local_endpoint
from phone_side.lab.sim.platform import SimPlatform
from shared import Mode, MonotonicClock, SessionConfig, Telemetry, open_session
from tests.car.helpers import FakePolicy

RATE_HZ = 30.0
# A tick is "on time" when it starts at most this long after it was due (previous tick + one
# period). 100 ms is 3 periods at 30 Hz: the 2 cores are shared with other engineers' jobs
# (load average ~4 while these were written), and a starved process misses its slot now and
# then whatever the network does (gaps up to ~100 ms were measured before and after faults
# alike); a loop blocked on the network would be late by a TCP or zenoh timeout, seconds.
ON_TIME_TOLERANCE_S = 0.100
MAX_GAP_S = 0.5  # no tick may start later than this after the previous one
MAX_AGE_S = 1.0


@dataclass
class TickLog:
    """What each paced tick did, on the car's clock (time.monotonic_ns)."""

    t_ns: list[int] = field(default_factory=list)
    modes: list[Mode] = field(default_factory=list)
    ages_s: list[float | None] = field(default_factory=list)

    def add(self, report: TickReport) -> None:
        self.t_ns.append(report.t_ns)
        self.modes.append(report.decision.mode)
        self.ages_s.append(report.instruction_age_s)

    def on_time_fraction(self, period_s: float, since_ns: int = 0) -> tuple[float, int, int]:
        """(fraction on time, ticks judged, late ticks) over ticks after `since_ns`."""
        t = np.array(self.t_ns, dtype=np.int64)
        t = t[t >= since_ns]
        gaps_s = np.diff(t) / 1e9
        late = int(np.sum(gaps_s > period_s + ON_TIME_TOLERANCE_S))
        judged = int(gaps_s.size)
        return (1.0 - late / judged if judged else 1.0), judged, late

    def first(self, mode: Mode, after_ns: int) -> int | None:
        """Car time of the first tick in `mode` at or after `after_ns`."""
        for t_ns, m in zip(list(self.t_ns), list(self.modes), strict=False):
            if t_ns >= after_ns and m is mode:
                return t_ns
        return None

    def last_mode(self) -> Mode | None:
        return self.modes[-1] if self.modes else None


class SimCar:
    """The simulated car (HallwaySim, S010) driving paced on a thread, on a connecting zenoh
    peer: it opens without a server and reconnects by itself after a restart."""

    def __init__(self, endpoint: str, vehicle: str = "car-1", rate_hz: float = RATE_HZ) -> None:
        from phone_side.lab.sim.hallway_sim import HallwaySim

        self.vehicle = vehicle
        self.rate_hz = rate_hz
        self._exit = contextlib.ExitStack()
        config = SessionConfig(mode="peer", listen=("tcp/127.0.0.1:0",), connect=(endpoint,))
        session = self._exit.enter_context(open_session(config))
        self.clock = MonotonicClock()
        self.platform = self._exit.enter_context(
            SimPlatform(HallwaySim("S010", seed=0, control_hz=rate_hz), self.clock)
        )
        self.link = ZenohLink(session, vehicle, jpeg_quality=70)
        self._exit.callback(self.link.close)
        # Creeps forward (0.05 m/s) so a run never reaches the cone.
        self.policy = FakePolicy(steer=0.05, throttle=0.05)
        self.loop = ControlLoop(
            # As `codriver-car drive --platform sim` has it: simulation time advances per
            # tick, so the deadline stop is off; lateness is measured here instead.
            # The fake policy has no class head: it is asked for advice at one rate.
            DriveSettings(
                rate_hz=rate_hz,
                max_age_s=MAX_AGE_S,
                max_missed_deadlines=0,
                idle_advise_hz=DriveSettings().advise_hz,
                inflight=1,
            ),
            vehicle=vehicle,
            camera=self.platform.camera,
            actuator=self.platform.actuator,
            policy=self.policy,
            clock=self.clock,
            link=self.link,
        )
        self.log = TickLog()
        self.episodes = 1
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._drive, name="sim-car", daemon=True)

    def _on_tick(self, report: TickReport) -> None:
        self.log.add(report)
        if self.platform.done:  # never expected at 0.05 m/s, but a new episode is harmless
            self.platform.reset(None)
            self.episodes += 1

    def _drive(self) -> None:
        try:
            self.loop.run(self._stop, on_tick=self._on_tick)
        except BaseException as err:  # reported to the test, which fails on it
            self.error = err

    def start(self) -> SimCar:
        # The first frame is rendered now, not at construction: a server that took longer to
        # start than camera_stall_s must not make the first tick a camera stall.
        self.platform.reset(0)
        self._thread.start()
        return self

    def now_ns(self) -> int:
        return self.clock.now_ns()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10.0)
        self._exit.close()


def wait_for_mode(car: SimCar, mode: Mode, timeout_s: float) -> int | None:
    """Wait until the car's loop reports `mode`; the car time of that tick, or None."""
    start_ns = car.now_ns()
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = car.log.first(mode, start_ns)
        if found is not None:
            return found
        time.sleep(0.01)
    return car.log.first(mode, start_ns)


class RestartableServer:
    """`codriver-server --backend oracle` on a fixed endpoint; kill, freeze, restart it."""

    def __init__(self, endpoint: str) -> None:
        self.endpoint = endpoint
        self.process: ServerProcess | None = None
        self.starts = 0

    def start(self) -> ServerProcess:
        args = ["--backend", "oracle", "--listen", self.endpoint, "--http", "off"]
        args += ["--server-id", f"advisor-{self.starts}", "--log-level", "WARNING"]
        self.process = ServerProcess(args, ready_timeout_s=60.0).start()
        self.starts += 1
        return self.process

    def signal(self, signum: int) -> None:
        assert self.process is not None
        os.kill(self.process.pid, signum)

    def kill(self) -> None:
        self.signal(signal.SIGKILL)
        assert self.process is not None
        self.process.stop()  # reaps it (the process is gone already)

    def close(self) -> None:
        if self.process is not None:
            with contextlib.suppress(ProcessLookupError):
                self.signal(signal.SIGCONT)  # never leave a frozen process behind
            self.process.stop()


@pytest.fixture
def endpoint() -> str:
    return free_local_endpoint()


@pytest.fixture
def server(endpoint: str) -> Iterator[RestartableServer]:
    restartable = RestartableServer(endpoint)
    try:
        yield restartable
    finally:
        restartable.close()


@pytest.fixture
def sim_car(endpoint: str) -> Iterator[SimCar]:
    car = SimCar(endpoint)
    try:
        yield car
    finally:
        car.close()


class LiveCamera:
    """A fast fake camera: every `latest()` is a fresh frame stamped now, with `meta` (the
    server's test backends read the vehicle from it); `stalled` freezes it."""

    def __init__(self, clock: MonotonicClock, meta: dict[str, Any] | None = None) -> None:
        self.clock = clock
        self.meta = meta
        self.stalled = False
        self._image = np.random.default_rng(0).integers(40, 200, (48, 64, 3), dtype=np.uint8)
        self._index = 0
        self._latest: CameraFrame | None = None

    def latest(self) -> CameraFrame:
        if not self.stalled or self._latest is None:
            self._latest = CameraFrame(self._image, self.clock.now_ns(), self._index, self.meta)
            self._index += 1
        return self._latest

    def close(self) -> None:
        pass


class NullActuator:
    def __init__(self) -> None:
        self.last: tuple[float, float] | None = None

    def apply(self, steering: float, throttle: float) -> None:
        self.last = (steering, throttle)

    def halt(self) -> None:
        self.last = (0.0, 0.0)

    def close(self) -> None:
        pass


class AgeRecordingLink:
    """Wraps a ZenohLink; records each arriving instruction's age on the car's clock (the
    wire is decoded a second time here, for the figures only)."""

    def __init__(self, link: ZenohLink, clock: MonotonicClock) -> None:
        self.link = link
        self.clock = clock
        self.ages_s: list[float] = []

    def offer_frame(self, job: FrameJob) -> bool:
        return self.link.offer_frame(job)

    def offer_telemetry(self, telemetry: Telemetry) -> None:
        self.link.offer_telemetry(telemetry)

    def poll_instructions(self) -> list[bytes]:
        from shared import Instruction, ProtocolError, decode_as

        payloads = self.link.poll_instructions()
        now_ns = self.clock.now_ns()
        for payload in payloads:
            try:
                answer = decode_as(payload, Instruction)
            except ProtocolError:
                continue
            self.ages_s.append((now_ns - answer.t_capture_ns) / 1e9)
        return payloads

    def poll_controls(self) -> list[bytes]:
        return self.link.poll_controls()


class FastCar:
    """The real control loop and ZenohLink with a fast fake camera and policy, paced on a
    thread (where the simulator is not the point)."""

    def __init__(
        self,
        session: zenoh.Session,
        vehicle: str,
        *,
        rate_hz: float = RATE_HZ,
        max_age_s: float = MAX_AGE_S,
        camera_stall_s: float = DriveSettings().camera_stall_s,
        **drive: Any,
    ) -> None:
        """`drive`: further DriveSettings fields (inflight, advise_hz, ...)."""

        self.vehicle = vehicle
        self.rate_hz = rate_hz
        self.clock = MonotonicClock()
        self.camera = LiveCamera(self.clock, {"vehicle": vehicle})
        self.actuator = NullActuator()
        self.zenoh_link = ZenohLink(session, vehicle, jpeg_quality=70)
        self.link = AgeRecordingLink(self.zenoh_link, self.clock)
        self.policy = FakePolicy()
        self.loop = ControlLoop(
            DriveSettings(
                **{  # the fake policy has no class head: one rate, and one frame in flight
                    "idle_advise_hz": drive.get("advise_hz", DriveSettings().advise_hz),
                    "inflight": 1,
                    **drive,
                },
                rate_hz=rate_hz,
                max_age_s=max_age_s,
                camera_stall_s=camera_stall_s,
                max_missed_deadlines=0,
            ),
            vehicle=vehicle,
            camera=self.camera,
            actuator=self.actuator,
            policy=self.policy,
            clock=self.clock,
            link=self.link,
        )
        self.log = TickLog()
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._drive, name=f"car-{vehicle}", daemon=True)
        self._closed = False

    def _drive(self) -> None:
        try:
            self.loop.run(self._stop, on_tick=self.log.add)
        except BaseException as err:
            self.error = err

    def start(self) -> FastCar:
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop driving and close the link; safe to call twice."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=10.0)
        if not self._closed:
            self._closed = True
            self.zenoh_link.close()
