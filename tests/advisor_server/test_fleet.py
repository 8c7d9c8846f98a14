"""Replicas split the cars by rendezvous hashing over the live advisors' liveliness tokens:
the assignment itself, then three `codriver-server` processes behind a router with 30 cars:
one owner per car, no double work, failover after SIGKILL, and the return."""

from __future__ import annotations

import collections
import itertools
import os
import signal
import threading
import time
from collections.abc import Iterator

import pytest

from advisor_server.fleet import owner_of
from phone_side.lab.evaluation.server_process import ServerProcess
from shared import SessionConfig, open_session
from tests.advisor_server.conftest import Car, frame
from tests.conftest import free_tcp_port, wait_until

REPLICAS = ("advisor-a", "advisor-b", "advisor-c")
CARS = [f"car-{n:02d}" for n in range(30)]
FRAME_HZ = 10.0


def test_rendezvous_moves_only_the_cars_it_must() -> None:
    vehicles = [f"car-{n}" for n in range(3000)]
    three = {v: owner_of(v, REPLICAS) for v in vehicles}
    counts = collections.Counter(three.values())
    assert all(800 <= counts[r] <= 1200 for r in REPLICAS), counts  # about a third each
    two = {v: owner_of(v, REPLICAS[:2]) for v in vehicles}
    moved = [v for v in vehicles if two[v] != three[v]]
    assert all(three[v] == "advisor-c" for v in moved)  # only the leaver's cars move
    assert len(moved) == counts["advisor-c"]
    assert owner_of("car-7", reversed(REPLICAS)) == owner_of("car-7", REPLICAS)


class Traffic:
    """30 cars publishing frames (with their oracle label) at FRAME_HZ on a thread, and every
    instruction recorded as (car time, vehicle, frame seq, server)."""

    def __init__(self, car: Car) -> None:
        self.car = car
        self.answers: list[tuple[float, str, int, str]] = []
        self._stop = threading.Event()
        self._sender = threading.Thread(target=self._send, daemon=True)
        self._reader = threading.Thread(target=self._read, daemon=True)

    def start(self) -> Traffic:
        for vehicle in CARS:
            self.car.publisher(vehicle)
        self._sender.start()
        self._reader.start()
        return self

    def _send(self) -> None:
        seq = 0
        while not self._stop.wait(1.0 / FRAME_HZ):
            seq += 1
            for vehicle in CARS:
                self.car.send(frame(vehicle, seq, {"oracle": "LEFT"}))

    def _read(self) -> None:
        while not self._stop.is_set():
            for answer in self.car.collect(1, timeout_s=0.1):
                self.answers.append(
                    (time.monotonic(), answer.vehicle, answer.frame_seq, answer.server)
                )

    def between(self, t0: float, t1: float) -> list[tuple[float, str, int, str]]:
        return [a for a in list(self.answers) if t0 <= a[0] < t1]

    def close(self) -> None:
        self._stop.set()
        self._sender.join(timeout=5.0)
        self._reader.join(timeout=5.0)


def _owners(answers: list[tuple[float, str, int, str]]) -> dict[str, set[str]]:
    owners: dict[str, set[str]] = collections.defaultdict(set)
    for _, vehicle, _, server in answers:
        owners[vehicle].add(server)
    return owners


def _twice(answers: list[tuple[float, str, int, str]]) -> float:
    per_frame = collections.Counter((vehicle, seq) for _, vehicle, seq, _ in answers)
    return sum(1 for n in per_frame.values() if n > 1) / max(1, len(per_frame))


@pytest.fixture
def router() -> Iterator[str]:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    with open_session(SessionConfig(mode="router", listen=(endpoint,))):
        yield endpoint


def _replica(endpoint: str, server_id: str) -> ServerProcess:
    args = ["--backend", "oracle", "--mode", "client", "--connect", endpoint, "--http", "off",
            "--server-id", server_id, "--log-level", "WARNING"]  # fmt: skip
    return ServerProcess(args, ready_timeout_s=60.0).start()


def test_three_replicas_share_thirty_cars_and_stand_in_for_each_other(router: str) -> None:
    replicas = {server_id: _replica(router, server_id) for server_id in REPLICAS}
    with open_session(SessionConfig(mode="client", connect=(router,))) as session:
        car = Car(session)
        car.listen()
        traffic = Traffic(car).start()
        try:
            assert wait_until(lambda: len(_owners(traffic.answers)) == len(CARS), 10.0)
            time.sleep(1.5)  # every replica has seen the others' tokens
            t0 = time.monotonic()
            time.sleep(3.0)
            steady = traffic.between(t0, time.monotonic())
            # SIGKILL one: its cars go to the others.
            victim = "advisor-b"
            orphans = [v for v in CARS if owner_of(v, REPLICAS) == victim]
            os.kill(replicas[victim].pid, signal.SIGKILL)
            t_kill = time.monotonic()
            replicas.pop(victim).stop()
            survivors = [r for r in REPLICAS if r != victim]

            def orphans_answered() -> bool:
                late = traffic.between(t_kill, time.monotonic())
                return {v for _, v, _, s in late if s in survivors} >= set(orphans)

            assert wait_until(orphans_answered, 5.0)
            failover_s = time.monotonic() - t_kill
            time.sleep(2.0)
            t1 = time.monotonic()
            time.sleep(2.0)
            after_kill = traffic.between(t1, time.monotonic())
            # It comes back: its cars move back, with no frame unanswered meanwhile.
            replicas[victim] = _replica(router, victim)
            t_back = time.monotonic()
            time.sleep(3.0)
            t2 = time.monotonic()
            time.sleep(2.0)
            back = traffic.between(t2, time.monotonic())
            around_return = traffic.between(t_back - 1.0, t2)
        finally:
            traffic.close()
            car.close()
            for process in replicas.values():
                process.stop()
    print(
        f"steady: {len(steady)} answers, twice {_twice(steady):.1%}; failover "
        f"{failover_s:.2f} s; after kill twice {_twice(after_kill):.1%}; back twice "
        f"{_twice(back):.1%}"
    )
    for answers, live in ((steady, REPLICAS), (after_kill, survivors), (back, REPLICAS)):
        owners = _owners(answers)
        assert set(owners) == set(CARS)
        assert {v: s for v, s in owners.items() if s != {owner_of(v, live)}} == {}
        assert _twice(answers) <= 0.05
    assert failover_s <= 2.0
    assert orphans and {v for _, v, _, s in back if s == victim} == set(orphans)
    # Around the return every car kept being answered: no second without an answer.
    for vehicle in orphans:
        times = sorted(t for t, v, _, _ in around_return if v == vehicle)
        gaps = [b - a for a, b in itertools.pairwise(times)]
        assert times and max(gaps, default=0.0) < 1.0, vehicle
