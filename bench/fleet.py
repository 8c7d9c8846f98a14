"""Advisor replicas on one prefix behind a router: do more replicas do more work?

1. Throughput: 1, 2 and 3 replicas, each with a model that takes `--model-s` and runs two
   frames at a time (so a replica answers at most 2 / model-s a second), against `--vehicles`
   cars at 10 Hz. Prints answers/s, its ratio to one replica's, and the share of frames
   answered twice. The replicas run in this process (each its own zenoh session), the router
   too; the cars publish from a thread.
2. Failover: three `codriver-server --backend oracle` processes; one is SIGKILLed, then
   started again, `--rounds` times. Prints, over the dead replica's cars, the gap from the kill
   to each car's first answer by another replica (p50 / p99), and the longest silence any car
   saw while the replica came back.

    python -m bench.fleet [--duration 8] [--vehicles 60] [--model-s 0.1] [--rounds 3] [--json]
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import itertools
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from advisor_server import AdvisorServer, ServerConfig
from advisor_server.fleet import owner_of
from bench.advisor import SleepBackend
from bench.report import add_json_flag, emit_json, print_table
from phone_side.lab.evaluation.server_process import ServerProcess, free_local_endpoint
from shared import (
    Frame,
    Instruction,
    Keys,
    SessionConfig,
    decode_as,
    encode,
    encode_jpeg,
    has_subscribers,
    open_session,
    undeclare,
)

KEYS = Keys()
FRAME_HZ = 10.0
JPEG = encode_jpeg(np.full((32, 64, 3), 128, np.uint8), 80)


class Cars:
    """`count` cars publishing frames at FRAME_HZ; every answer kept as (time, car, seq, server)."""

    def __init__(self, session: Any, count: int) -> None:
        self.names = [f"car-{n:03d}" for n in range(count)]
        self.answers: list[tuple[float, str, int, str]] = []
        self._subscriber = session.declare_subscriber(KEYS.all_of("instruction"), self._answer)
        self._publishers = [session.declare_publisher(KEYS.frame(name)) for name in self.names]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._send, daemon=True)

    def _answer(self, sample: Any) -> None:
        answer = decode_as(sample.payload.to_bytes(), Instruction)
        self.answers.append((time.monotonic(), answer.vehicle, answer.frame_seq, answer.server))

    def _send(self) -> None:
        for seq in itertools.count(1):
            if self._stop.wait(1.0 / FRAME_HZ):
                return
            for name, publisher in zip(self.names, self._publishers, strict=True):
                frame = Frame(vehicle=name, seq=seq, t_capture_ns=time.monotonic_ns(),
                              width=64, height=32, image=JPEG, meta={"oracle": "LEFT"})  # fmt: skip
                publisher.put(encode(frame))

    def start(self, timeout_s: float = 20.0) -> Cars:
        deadline = time.monotonic() + timeout_s
        while not all(has_subscribers(p) for p in self._publishers):
            if time.monotonic() > deadline:
                raise TimeoutError("no advisor subscribed to the cars' frames")
            time.sleep(0.01)
        self._thread.start()
        return self

    def since(self, t0: float) -> list[tuple[float, str, int, str]]:
        return [a for a in list(self.answers) if a[0] >= t0]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        undeclare(self._subscriber, *self._publishers)


@contextlib.contextmanager
def router() -> Iterator[str]:
    endpoint = free_local_endpoint()
    with open_session(SessionConfig(mode="router", listen=(endpoint,))):
        yield endpoint


def client(endpoint: str) -> contextlib.AbstractContextManager[Any]:
    return open_session(SessionConfig(mode="client", connect=(endpoint,)))


def _stop_all(processes: dict[str, ServerProcess]) -> None:
    for process in processes.values():
        process.stop()


def twice(answers: list[tuple[float, str, int, str]]) -> float:
    per_frame = collections.Counter((car, seq) for _, car, seq, _ in answers)
    return sum(1 for n in per_frame.values() if n > 1) / max(1, len(per_frame))


def throughput(replicas: int, args: argparse.Namespace) -> dict[str, Any]:
    with router() as endpoint, contextlib.ExitStack() as stack:
        for n in range(replicas):
            config = ServerConfig(
                backend="oracle", http=None, server_id=f"replica-{n}", max_concurrency=2,
                session=SessionConfig(mode="client", connect=(endpoint,)),
            )  # fmt: skip
            stack.enter_context(AdvisorServer(config, SleepBackend(args.model_s)))
        cars = Cars(stack.enter_context(client(endpoint)), args.vehicles).start()
        stack.callback(cars.close)
        time.sleep(2.0)  # the replicas have seen each other's tokens
        t0 = time.monotonic()
        time.sleep(args.duration)
        answers = cars.since(t0)
    return {
        "replicas": replicas,
        "answers_per_s": round(len(answers) / args.duration, 1),
        "answered_twice": round(twice(answers), 4),
    }


def _replica(endpoint: str, server_id: str) -> ServerProcess:
    return ServerProcess(
        ["--backend", "oracle", "--mode", "client", "--connect", endpoint, "--http", "off",
         "--server-id", server_id, "--log-level", "WARNING"],
    ).start()  # fmt: skip


def failover(args: argparse.Namespace) -> dict[str, Any]:
    ids = ("replica-a", "replica-b", "replica-c")
    gaps_s: list[float] = []
    silences_s: list[float] = []
    with router() as endpoint, contextlib.ExitStack() as stack:
        processes = {server_id: _replica(endpoint, server_id) for server_id in ids}
        stack.callback(_stop_all, processes)
        cars = Cars(stack.enter_context(client(endpoint)), args.vehicles).start()
        stack.callback(cars.close)
        time.sleep(2.0)
        for victim in itertools.islice(itertools.cycle(ids), args.rounds):
            orphans = {car for car in cars.names if owner_of(car, ids) == victim}
            os.kill(processes[victim].pid, signal.SIGKILL)
            t_kill = time.monotonic()
            processes.pop(victim).stop()
            time.sleep(2.5)
            first: dict[str, float] = {}
            for t, car, _, server in cars.since(t_kill):
                if car in orphans and server != victim and car not in first:
                    first[car] = t
            gaps_s += [first.get(car, float("inf")) - t_kill for car in orphans]
            t_back = time.monotonic()
            processes[victim] = _replica(endpoint, victim)
            time.sleep(2.5)
            for car in orphans:
                times = sorted(t for t, c, _, _ in cars.since(t_back - 0.5) if c == car)
                silences_s.append(max((b - a for a, b in itertools.pairwise(times)), default=0.0))
    gaps = np.asarray(gaps_s)
    return {
        "rounds": args.rounds,
        "orphaned_cars": len(gaps_s),
        "failover_p50_s": round(float(np.percentile(gaps, 50)), 3),
        "failover_p99_s": round(float(np.percentile(gaps, 99)), 3),
        "longest_silence_on_return_s": round(max(silences_s, default=0.0), 3),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=8.0, help="seconds measured per case")
    parser.add_argument("--vehicles", type=int, default=60)
    parser.add_argument("--model-s", type=float, default=0.1, help="the model's time per frame")
    parser.add_argument("--rounds", type=int, default=3, help="kills in the failover part")
    add_json_flag(parser)
    args = parser.parse_args()
    cases = [throughput(n, args) for n in (1, 2, 3)]
    base = cases[0]["answers_per_s"] or 1.0
    rows = [[c["replicas"], c["answers_per_s"], f"{c['answers_per_s'] / base:.2f}x",
             f"{c['answered_twice']:.1%}"] for c in cases]  # fmt: skip
    print_table(
        f"throughput: {args.vehicles} cars at {FRAME_HZ:g} Hz, model {args.model_s:g} s, "
        f"2 at a time per replica (at most {2 / args.model_s:g} answers/s each)",
        ["replicas", "answers/s", "vs 1 replica", "answered twice"], rows,
    )  # fmt: skip
    fail = failover(args)
    print_table(
        f"failover: 3 oracle replicas, one SIGKILLed and restarted, {fail['rounds']} rounds",
        ["orphaned cars", "gap p50 s", "gap p99 s", "longest silence on return s"],
        [[fail["orphaned_cars"], fail["failover_p50_s"], fail["failover_p99_s"],
          fail["longest_silence_on_return_s"]]],
    )  # fmt: skip
    emit_json(args, {"throughput": cases, "failover": fail})
    return 0


if __name__ == "__main__":
    sys.exit(main())
