"""Helpers for the advisor tests: frames, a scriptable fake backend, a running server."""

from __future__ import annotations

import asyncio
import dataclasses
import queue
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
import zenoh

from advisor_server import AdvisorServer, ServerConfig
from advisor_server.backends import Advice, AdviceRequest
from shared import (
    Command,
    Frame,
    Instruction,
    Keys,
    decode_as,
    encode,
    encode_jpeg,
    has_subscribers,
    undeclare,
)
from tests.conftest import Loopback, wait_until

KEYS = Keys()


def jpeg(width: int = 64, height: int = 32, value: int = 128) -> bytes:
    return encode_jpeg(np.full((height, width, 3), value, dtype=np.uint8), 85)


JPEG = jpeg()


def frame(vehicle: str, seq: int, meta: dict[str, Any] | None = None, image: bytes = JPEG) -> Frame:
    return Frame(
        vehicle=vehicle,
        seq=seq,
        t_capture_ns=1_000_000 + seq,
        width=64,
        height=32,
        image=image,
        meta=meta,
    )


class FakeBackend:
    """Answers `meta["answer"]` (or LEFT) after `meta["delay_s"]` (or `delay_s`); records
    how many calls run at once, overall and per vehicle."""

    name = "fake"
    model = "fake-1"

    def __init__(self, delay_s: float = 0.0, is_ready: bool = True) -> None:
        self.delay_s = delay_s
        self.is_ready = is_ready
        self.running = 0
        self.max_running = 0
        self.running_by: dict[str, int] = {}
        self.max_running_by: dict[str, int] = {}
        self.calls = 0
        self.raise_error: BaseException | None = None

    async def start(self) -> None:
        return None

    async def advise(self, request: AdviceRequest) -> Advice:
        meta = request.meta or {}
        who = request.vehicle or ""  # the service says which car sent the frame
        self.calls += 1
        self.running += 1
        self.running_by[who] = self.running_by.get(who, 0) + 1
        self.max_running = max(self.max_running, self.running)
        self.max_running_by[who] = max(self.max_running_by.get(who, 0), self.running_by[who])
        try:
            await asyncio.sleep(float(meta.get("delay_s", self.delay_s)))
            if self.raise_error is not None:
                raise self.raise_error
            answer = Command(meta.get("answer", "LEFT"))
            return Advice(answer, f"fake says {answer.value}", confidence=0.5)
        finally:
            self.running -= 1
            self.running_by[who] -= 1

    async def ready(self) -> bool:
        return self.is_ready

    async def close(self) -> None:
        return None


@dataclasses.dataclass
class Car:
    """The car side of a test: publishes frames, collects instructions per vehicle.

    Its publishers BLOCK under congestion: zenoh's default drops, and a test frame the transport
    dropped (say, right after a 4 MiB one on a busy machine) would read as a server bug.
    """

    session: zenoh.Session
    answers: queue.Queue[Instruction] = dataclasses.field(default_factory=queue.Queue)
    _subscriber: Any = None
    _publishers: dict[str, Any] = dataclasses.field(default_factory=dict)

    def listen(self) -> None:
        self._subscriber = self.session.declare_subscriber(
            KEYS.all_of("instruction"),
            lambda s: self.answers.put(decode_as(s.payload.to_bytes(), Instruction)),
        )

    def publisher(self, vehicle: str) -> Any:
        if vehicle not in self._publishers:
            publisher = self.session.declare_publisher(
                KEYS.frame(vehicle), congestion_control=zenoh.CongestionControl.BLOCK
            )
            assert wait_until(lambda: has_subscribers(publisher))
            self._publishers[vehicle] = publisher
        return self._publishers[vehicle]

    def send(self, message: Frame) -> None:
        self.publisher(message.vehicle).put(encode(message))

    def send_raw(self, vehicle: str, payload: bytes) -> None:
        self.publisher(vehicle).put(payload)

    def collect(self, count: int, timeout_s: float = 5.0) -> list[Instruction]:
        got = []
        for _ in range(count):
            try:
                got.append(self.answers.get(timeout=timeout_s))
            except queue.Empty:
                break
        return got

    def close(self) -> None:
        for publisher in self._publishers.values():
            undeclare(publisher)
        if self._subscriber is not None:
            undeclare(self._subscriber)


def server_config(loopback: Loopback, **overrides: Any) -> ServerConfig:
    values: dict[str, Any] = {"backend": "oracle", "http": None, "server_id": "srv-test"}
    values.update(overrides)
    return ServerConfig(session=loopback.server_config, **values)


@pytest.fixture
def car(loopback: Loopback) -> Iterator[Car]:
    the_car = Car(loopback.car)
    the_car.listen()
    yield the_car
    the_car.close()


@pytest.fixture
def start_server(loopback: Loopback) -> Iterator[Callable[..., AdvisorServer]]:
    """start_server(backend=None, **config) -> a started server on the loopback's session."""
    started: list[AdvisorServer] = []

    def start(backend: Any = None, **overrides: Any) -> AdvisorServer:
        server = AdvisorServer(server_config(loopback, **overrides), backend, loopback.server)
        server.start()
        started.append(server)
        return server

    yield start
    for server in started:
        server.stop()
