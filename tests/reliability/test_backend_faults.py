"""Backends that hang, fail, answer garbage or answer too late, each for its own vehicle on one
in-process AdvisorServer, while a well-behaved vehicle shares the server. Five real control
loops (fast fake camera and policy, real ZenohLink) drive over the zenoh loopback.

The misbehaving vehicles' cars never use a command (nothing wrong, nothing stale), the server
answers them with nil commands counted under a reason, and the good vehicle is not delayed.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from advisor_server import AdvisorServer, ServerConfig
from advisor_server.backends import Advice, AdviceRequest, BackendError
from advisor_server.backends.base import WorkerThreads
from shared import Command, Mode
from tests.conftest import Loopback
from tests.reliability.conftest import MAX_AGE_S, FastCar

SERVER_TIMEOUT_S = 0.8
GOOD_DELAY_S = 0.02
LATE_MAX_AGE_S = 0.3  # the "late" vehicle's car accepts answers at most this old
LATE_DELAY_S = 0.5  # within the server's budget, too old for that car
DRIVE_S = 5.0

GARBAGE: list[Any] = [
    None,
    "LEFT",
    42,
    {"command": "LEFT"},
    Advice("LEFT", "a string, not a Command"),  # type: ignore[arg-type]  # garbage on purpose
    Advice(Command.LEFT, "confidence out of range", confidence=7.0),
    Advice(Command.LEFT, "confidence not a number", confidence=math.nan),
    Advice(Command.LEFT, b"bytes for text"),  # type: ignore[arg-type]  # garbage on purpose
    Advice(None, "nil with a reason that is not a string", reason=3),  # type: ignore[arg-type]  # garbage
    Advice(Command.LEFT, "a next decision with no end to follow", then_command=Command.RIGHT),
    Advice(
        Command.LEFT,
        "a next decision ending first",
        valid_for_m=2.0,
        then_command=Command.RIGHT,
        then_valid_for_m=0.0,
    ),
    Advice(Command.LEFT, "an end with no next decision", valid_for_m=2.0, then_valid_for_m=3.0),
]


class ByVehicleBackend:
    """Behaves per vehicle (read from the frame's meta): good, hang, stuck, error, garbage,
    late."""

    name = "by-vehicle"
    model = "faults-1"

    def __init__(self) -> None:
        self.calls: dict[str, int] = {}
        self._garbage = itertools.cycle(GARBAGE)
        self._errors = itertools.cycle([BackendError("http_503", "overloaded"), RuntimeError("x")])
        self._threads = WorkerThreads(2, "stuck")

    async def start(self) -> None:
        return None

    async def advise(self, request: AdviceRequest) -> Advice:
        vehicle = str((request.meta or {}).get("vehicle"))
        self.calls[vehicle] = self.calls.get(vehicle, 0) + 1
        if vehicle == "good":
            await asyncio.sleep(GOOD_DELAY_S)
            return Advice(Command.RIGHT, "good")
        if vehicle == "hang":  # an HTTP call with no timeout of its own
            await asyncio.Event().wait()
        if vehicle == "stuck":  # a blocking model call on a worker thread (local_hf's shape)
            await self._threads.run(lambda: time.sleep(2.0))
        if vehicle == "error":
            raise next(self._errors)
        if vehicle == "late":
            await asyncio.sleep(LATE_DELAY_S)
            return Advice(Command.LEFT, "right answer, too late")
        answer: Advice = next(self._garbage)  # not an Advice at all, often: that is the test
        return answer

    async def ready(self) -> bool:
        return True

    async def close(self) -> None:
        self._threads.close()


VEHICLES = ("good", "hang", "stuck", "error", "garbage", "late")


@pytest.fixture
def fleet(loopback: Loopback) -> Iterator[tuple[AdvisorServer, dict[str, FastCar]]]:
    config = ServerConfig(
        backend="oracle",
        session=loopback.server_config,
        http=None,
        timeout_s=SERVER_TIMEOUT_S,
        max_concurrency=8,
    )
    server = AdvisorServer(config, ByVehicleBackend(), loopback.server)
    server.start()
    cars = {
        name: FastCar(loopback.car, name, max_age_s=LATE_MAX_AGE_S if name == "late" else MAX_AGE_S)
        for name in VEHICLES
    }
    try:
        yield server, cars
    finally:
        for car in cars.values():
            car.close()
        server.stop()


def test_bad_backends_never_steer_a_car_nor_delay_another(
    fleet: tuple[AdvisorServer, dict[str, FastCar]],
) -> None:
    server, cars = fleet
    for car in cars.values():
        car.start()
    time.sleep(DRIVE_S)
    for car in cars.values():
        car.close()
    good = cars["good"]
    ages = np.array(good.link.ages_s)
    advised = good.loop.ticks_by_mode[Mode.ADVISED]
    errors = server.stats.backend_errors.by_label("reason")
    print(
        f"good: {len(ages)} answers, age p50 {np.percentile(ages, 50) * 1e3:.1f} ms, p99 "
        f"{np.percentile(ages, 99) * 1e3:.1f} ms, advised {advised}/{good.loop.ticks} ticks; "
        f"backend errors {errors}; car rejects "
        + ", ".join(f"{n}={dict(c.loop.cache.rejected)}" for n, c in cars.items() if n != "good")
    )
    for name, car in cars.items():
        assert car.error is None, (name, car.error)
        assert car.loop.ticks_by_mode[Mode.STOPPED] == 0, name
    # The good vehicle: answered all along, never held back by the others.
    assert len(ages) >= 0.8 * DRIVE_S * 10  # about --advise-hz answers a second
    assert np.percentile(ages, 99) < 0.25, ages
    assert advised >= 0.9 * good.loop.ticks
    assert set(good.policy.calls) <= {Command.RIGHT, None}
    # The others: never a command in use, whatever their backend did.
    for name in ("hang", "stuck", "error", "garbage", "late"):
        car = cars[name]
        assert car.loop.ticks_by_mode[Mode.ADVISED] == 0, name
        assert set(car.policy.calls) == {None}, name
    # Each failure was answered (nil command: the advisor is alive) and counted.
    for name in ("hang", "stuck", "error", "garbage"):
        assert cars[name].loop.cache.last_answer_ns is not None, name
        assert cars[name].loop.cache.accepted >= 1, name
    assert errors.get("timeout", 0) >= 2  # hang and stuck
    assert errors.get("http_503", 0) >= 1 and errors.get("exception_RuntimeError", 0) >= 1
    assert errors.get("bad_advice", 0) >= len(GARBAGE) - 1
    # Late answers are valid instructions, but older than max-age when they land: rejected.
    late = cars["late"].loop.cache
    assert late.rejected["late"] >= 2 and late.accepted == 0
    assert late.rejected["unknown_frame"] == 0  # the car sent those frames: late, not forged
    # The stuck backend held at most one global slot at a time (its vehicle's in-flight one).
    assert server.stats.instructions.get(command="RIGHT") >= len(ages)


class GarbageBackend:
    """Answers the next item of GARBAGE for every frame."""

    name = "garbage"
    model = "garbage-1"

    def __init__(self) -> None:
        self._answers = iter(GARBAGE)

    async def start(self) -> None:
        return None

    async def advise(self, request: AdviceRequest) -> Advice:
        answer: Advice = next(self._answers)  # GARBAGE: anything but a valid Advice
        return answer

    async def ready(self) -> bool:
        return True

    async def close(self) -> None:
        return None


def test_each_garbage_answer_becomes_a_counted_nil_instruction(loopback: Loopback) -> None:
    """Without the server's check each of these raised inside the job: no instruction at all
    (the car could not tell a live advisor from a dead one) and an asyncio error log."""
    from tests.advisor_server.conftest import Car, frame

    config = ServerConfig(backend="oracle", session=loopback.server_config, http=None)
    car = Car(loopback.car)
    car.listen()
    try:
        with AdvisorServer(config, GarbageBackend(), loopback.server) as server:
            for seq in range(1, len(GARBAGE) + 1):
                car.send(frame("car-1", seq))
                (answer,) = car.collect(1, timeout_s=3.0)
                assert (answer.frame_seq, answer.command) == (seq, None)
                assert "bad_advice" in (answer.reasoning or "")
            assert server.stats.backend_errors.get(reason="bad_advice") == len(GARBAGE)
            assert server.stats.no_command.get(reason="bad_advice") == len(GARBAGE)
    finally:
        car.close()
