"""Over real zenoh (the loopback fixture): the car loop against a stand-in advisor that answers,
is gone, is slow, or floods forged instructions. The loop keeps its rate in every case."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
import zenoh

from phone_side.car.advisor_link import ZenohLink
from phone_side.car.control_loop import ControlLoop
from phone_side.car.settings import DriveSettings
from phone_side.lab.sim.platform import SimPlatform
from shared import (
    Command,
    Control,
    ControlAction,
    Frame,
    Keys,
    Mode,
    MonotonicClock,
    Telemetry,
    decode_as,
    encode,
    undeclare,
)
from tests.car.helpers import VEHICLE, FakePolicy, FakeSim, instruction_for
from tests.conftest import Loopback, wait_until

KEYS = Keys()
RATE_HZ = 30.0


class Responder:
    """Answers each frame with `command` after `delay_s`, on its own thread (never in a zenoh
    callback). With `forge` it also floods forged instructions as fast as it can."""

    def __init__(
        self,
        session: zenoh.Session,
        *,
        command: Command = Command.RIGHT,
        delay_s: float = 0.0,
        forge: bool = False,
    ) -> None:
        self.session = session
        self.command = command
        self.delay_s = delay_s
        self.frames: list[Frame] = []
        self._frames = session.declare_subscriber(
            KEYS.frame(VEHICLE), zenoh.handlers.RingChannel(4)
        )
        self._pub = session.declare_publisher(KEYS.instruction(VEHICLE))
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._answer, daemon=True)]
        if forge:
            self._threads.append(threading.Thread(target=self._forge, daemon=True))
        self.forged = 0
        for thread in self._threads:
            thread.start()

    def _answer(self) -> None:
        while not self._stop.is_set():
            sample = self._frames.try_recv()
            if sample is None:
                time.sleep(0.002)
                continue
            frame = decode_as(sample.payload.to_bytes(), Frame)
            self.frames.append(frame)
            if self._stop.wait(self.delay_s):
                return
            self._pub.put(encode(instruction_for(frame.seq, frame.t_capture_ns, self.command)))

    def _forge(self) -> None:
        while not self._stop.is_set():
            seq = 1_000_000 + self.forged
            self._pub.put(encode(instruction_for(seq, time.monotonic_ns(), Command.LEFT)))
            self._pub.put(encode(instruction_for(1, 0, Command.LEFT, vehicle="car-9")))
            self._pub.put(b"\x93garbage")
            self.forged += 3
            if self.forged % 300 == 0:
                time.sleep(0.001)  # let the car's threads in now and then

    def close(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        undeclare(self._frames)
        undeclare(self._pub)


class Car:
    def __init__(self, loopback: Loopback, **config: Any) -> None:
        self.clock = MonotonicClock()
        self.sim = FakeSim(steps_to_goal=10**6)
        self.policy = FakePolicy()
        self.platform = SimPlatform(self.sim, self.clock)
        self.link = ZenohLink(loopback.car, VEHICLE, jpeg_quality=70)
        self.loop = ControlLoop(
            DriveSettings(rate_hz=RATE_HZ, **config),
            vehicle=VEHICLE,
            camera=self.platform.camera,
            actuator=self.platform.actuator,
            policy=self.policy,
            clock=self.clock,
            link=self.link,
        )
        self.platform.reset(0)

    def drive(self, ticks: int) -> tuple[float, int]:
        """Run paced; returns (achieved Hz over the run, deadlines missed)."""
        start_s = time.monotonic()
        before = self.loop.deadlines_missed
        self.loop.run(threading.Event(), max_ticks=ticks)
        return ticks / (time.monotonic() - start_s), self.loop.deadlines_missed - before


@pytest.fixture
def car(loopback: Loopback) -> Iterator[Car]:
    # The fake policy sees no decision ahead: ask at one rate, one frame in flight.
    car = Car(loopback, max_age_s=1.0, inflight=1, idle_advise_hz=10.0)
    try:
        yield car
    finally:
        car.link.close()


def test_advised_drive_end_to_end(loopback: Loopback, car: Car) -> None:
    telemetry = loopback.server.declare_subscriber(
        KEYS.telemetry(VEHICLE), zenoh.handlers.RingChannel(64)
    )
    control = loopback.server.declare_publisher(KEYS.control(VEHICLE))
    responder = Responder(loopback.server, command=Command.RIGHT)
    try:

        def vehicles() -> list[str]:
            replies = loopback.server.liveliness().get(KEYS.all_vehicles(), timeout=2.0)
            return [str(reply.ok.key_expr) for reply in replies if reply.ok]

        # the car's token reaches the server's session a moment after it is declared
        assert wait_until(lambda: vehicles() == [KEYS.vehicle_token(VEHICLE)], 6.0, 0.05)
        car.drive(45)
        assert car.loop.last is not None and car.loop.last.decision.mode is Mode.ADVISED
        assert car.loop.last.decision.command is Command.RIGHT
        reports = []
        while (sample := telemetry.try_recv()) is not None:
            reports.append(decode_as(sample.payload.to_bytes(), Telemetry))
        assert len(reports) >= 5
        advised = [r for r in reports if r.mode is Mode.ADVISED]
        assert advised and advised[-1].command is Command.RIGHT
        assert advised[-1].instruction_age_s is not None and advised[-1].instruction_age_s < 1.0
        # Frames go at about --advise-hz with one in flight; they are the car's JPEGs.
        assert 8 <= len(responder.frames) <= 16
        assert responder.frames[0].width == 320 and responder.frames[0].image[:2] == b"\xff\xd8"
        seqs = [f.seq for f in responder.frames]
        assert seqs == sorted(set(seqs))
        # An operator's stop over zenoh stops the car.
        control.put(encode(Control(vehicle=VEHICLE, action=ControlAction.STOP, reason="test")))
        assert wait_until(
            lambda: car.loop.tick().decision.mode is Mode.STOPPED, timeout_s=2.0, step_s=0.03
        )
        assert car.sim.applied[-1] == (0.0, 0.0)
    finally:
        responder.close()
        undeclare(control)
        undeclare(telemetry)


@pytest.mark.parametrize("advisor", ["gone", "slow", "flooding"])
def test_loop_keeps_its_rate(loopback: Loopback, car: Car, advisor: str) -> None:
    responder = None
    if advisor == "slow":
        responder = Responder(loopback.server, delay_s=0.7)
    elif advisor == "flooding":
        responder = Responder(loopback.server, delay_s=0.05, forge=True)
    try:
        achieved_hz, missed = car.drive(45)
    finally:
        if responder is not None:
            responder.close()
    # Generous bounds (2 shared cores): a behaviour check, not a timing benchmark.
    assert achieved_hz >= 0.8 * RATE_HZ, achieved_hz
    assert missed <= 45 * 0.25, missed
    assert car.loop.ticks_by_mode[Mode.STOPPED] == 0
    if advisor == "flooding":
        assert responder is not None and responder.forged > 100
        rejected = car.loop.cache.rejected
        assert rejected["unknown_frame"] + rejected["wrong_vehicle"] + rejected["malformed"] > 50
        # Forged instructions (all LEFT) are never used. Genuine answers may be pushed out of
        # the ring by the flood: the car then drives on its own head, which is safe.
        assert Command.LEFT not in car.policy.calls
    if advisor == "gone":
        assert car.loop.last is not None and car.loop.last.decision.mode is Mode.FALLBACK
        # With no advisor subscribed, no frame is sent to hold an in-flight slot.
        assert car.link.frames_unmatched > 0 and car.link.frames_published == 0
