"""Advisor server load: 50 simulated vehicles at 10 Hz against a zero-latency backend and one
that sleeps 1 s.

Prints, per backend: per-frame server overhead p50/p99 (receive to publish, minus model time
and minus the wait for the vehicle's own previous request), instructions/s, frames dropped as
superseded, frames still pending at the end, and the server's RSS at start and end. The server
runs in this process (its own numbers are exact); the vehicles run in a spawned process, over
zenoh on 127.0.0.1. `--json` adds one JSON object as the last line.

    python -m bench.advisor [--duration 30] [--vehicles 50] [--rate-hz 10] [--json]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing
import socket
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from advisor_server import Advice, AdviceRequest, AdvisorServer, ServerConfig
from shared import (
    Command,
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


class SleepBackend:
    """A model that takes `delay_s` and always answers MIDDLE (0: answers at once)."""

    name = "bench"

    def __init__(self, delay_s: float) -> None:
        self.delay_s = delay_s
        self.model = f"sleep-{delay_s:g}s"

    async def start(self) -> None:
        return None

    async def advise(self, request: AdviceRequest) -> Advice:
        if self.delay_s:
            await asyncio.sleep(self.delay_s)
        return Advice(Command.MIDDLE, "bench")

    async def ready(self) -> bool:
        return True

    async def close(self) -> None:
        return None


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def rss_mib() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def drive(endpoint: str, vehicles: int, rate_hz: float, duration_s: float, out: Any) -> None:
    """The vehicles (in a spawned process): publish frames on schedule, count answers."""
    rng = np.random.default_rng(0)
    image = encode_jpeg(rng.integers(60, 200, (160, 320, 3), dtype=np.uint8), 80)
    keys = Keys()
    answers = [0]
    config = SessionConfig(mode="client", connect=(endpoint,))
    with open_session(config) as session:
        sub = session.declare_subscriber(
            keys.all_of("instruction"),
            lambda s: (
                answers.__setitem__(0, answers[0] + 1)
                if decode_as(s.payload.to_bytes(), Instruction)
                else None
            ),
        )
        names = [f"car-{i:03d}" for i in range(vehicles)]
        publishers = [session.declare_publisher(keys.frame(name)) for name in names]
        deadline = time.monotonic() + 10
        while not all(has_subscribers(p) for p in publishers):
            if time.monotonic() > deadline:
                raise TimeoutError("the server did not match the publishers")
            time.sleep(0.01)
        period_s = 1.0 / rate_hz
        t0 = time.monotonic()
        sent, tick = 0, 0
        while tick * period_s < duration_s:
            for index, (name, publisher) in enumerate(zip(names, publishers, strict=True)):
                due = t0 + tick * period_s + index * period_s / vehicles
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                frame = Frame(
                    vehicle=name, seq=tick + 1, t_capture_ns=time.monotonic_ns(),
                    width=320, height=160, image=image,
                )  # fmt: skip
                publisher.put(encode(frame))
                sent += 1
            tick += 1
        time.sleep(1.5)  # the last answers (a 1 s model) come home
        undeclare(sub, *publishers)
    out.put({"sent": sent, "answers": answers[0], "image_bytes": len(image)})


def run_case(
    delay_s: float, concurrency: int, vehicles: int, rate_hz: float, duration_s: float
) -> dict[str, Any]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config = ServerConfig(
        backend="oracle",
        session=SessionConfig(mode="peer", listen=(endpoint,)),
        http=None,
        max_concurrency=concurrency,
        timeout_s=10.0,
    )
    context = multiprocessing.get_context("spawn")
    results = context.Queue()
    with AdvisorServer(config, backend=SleepBackend(delay_s)) as server:
        rss_start = rss_mib()
        car = context.Process(target=drive, args=(endpoint, vehicles, rate_hz, duration_s, results))
        car.start()
        outcome = results.get(timeout=duration_s + 60)
        car.join(timeout=10)
        rss_end = rss_mib()
        overhead = np.array(server.stats.overhead_samples_ns(), dtype=np.float64) / 1e6
        published = sum(server.stats.instructions.by_label("command").values())
        superseded = server.stats.frames_dropped.get(reason="superseded")
        pending = server.slots.pending()
        inflight = server.scheduler.active
    return {
        "backend": f"sleep {delay_s:g} s" if delay_s else "zero latency",
        "max_concurrency": concurrency,
        "frames_sent": outcome["sent"],
        "frame_bytes": outcome["image_bytes"],
        "overhead_p50_ms": round(float(np.percentile(overhead, 50)), 3),
        "overhead_p99_ms": round(float(np.percentile(overhead, 99)), 3),
        "instructions_per_s": round(published / duration_s, 1),
        "answers_received": outcome["answers"],
        "superseded": int(superseded),
        "pending_at_end": pending,
        "inflight_at_end": inflight,
        "rss_start_mib": round(rss_start, 1),
        "rss_end_mib": round(rss_end, 1),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0, help="seconds per case (30)")
    parser.add_argument("--vehicles", type=int, default=50)
    parser.add_argument("--rate-hz", type=float, default=10.0)
    parser.add_argument("--json", action="store_true", help="one JSON object as the last line")
    args = parser.parse_args()
    cases = [
        run_case(0.0, 8, args.vehicles, args.rate_hz, args.duration),
        run_case(1.0, 64, args.vehicles, args.rate_hz, args.duration),
    ]
    columns = [
        ("backend", "backend", 13), ("max_concurrency", "N", 3),
        ("frames_sent", "frames", 7), ("overhead_p50_ms", "ovh p50 ms", 10),
        ("overhead_p99_ms", "ovh p99 ms", 10), ("instructions_per_s", "instr/s", 8),
        ("superseded", "superseded", 10), ("pending_at_end", "pending", 7),
        ("rss_start_mib", "RSS0 MiB", 8), ("rss_end_mib", "RSS1 MiB", 8),
    ]  # fmt: skip
    print(f"{args.vehicles} vehicles x {args.rate_hz:g} Hz for {args.duration:g} s")
    print("  ".join(title.rjust(width) for _, title, width in columns))
    for case in cases:
        print("  ".join(str(case[key]).rjust(width) for key, _, width in columns))
    if args.json:
        print(json.dumps({"vehicles": args.vehicles, "rate_hz": args.rate_hz,
                          "duration_s": args.duration, "cases": cases}))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
