"""Soak: N simulated cars for D seconds against one advisor server with a 0.5 s backend.

Each car is the real control loop (`ControlLoop`, instruction cache, watchdog) with the real
zenoh link (`ZenohLink`: JPEG encoding and publishing on its worker thread), a fast fake
camera (a fresh 320x160 frame every tick) and a fake policy; the cars share one zenoh peer in
a spawned process, ticked round-robin by one paced thread. The server runs in this process
(`AdvisorServer` with a backend that sleeps `--backend-s`), so its figures are exact.

Prints instructions per second, per-vehicle answer age (car clock now - echoed t_capture_ns,
when the loop reads the answer) p50/p99, frames dropped as superseded, errors, and the RSS of
the server and of the car process at start (after warm-up), middle and end. Targets: RSS
growth after warm-up < 20 MB, answer age p99 < 2x backend latency, no errors.

    python -m bench.soak [--cars 50] [--duration 600] [--backend-s 0.5] [--json]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import multiprocessing
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from advisor_server import Advice, AdviceRequest, AdvisorServer, ServerConfig
from bench.report import add_json_flag, emit_json, percentiles_ms, print_table
from shared import Command, Mode, SessionConfig

GROWTH_LIMIT_MIB = 20 / 1.048576  # 20 MB


class SleepBackend:
    """A model that takes `delay_s` and answers MIDDLE."""

    name = "soak"
    model = "sleep"

    def __init__(self, delay_s: float) -> None:
        self.delay_s = delay_s

    async def start(self) -> None:
        return None

    async def advise(self, request: AdviceRequest) -> Advice:
        await asyncio.sleep(self.delay_s)
        return Advice(Command.MIDDLE, "soak")

    async def ready(self) -> bool:
        return True

    async def close(self) -> None:
        return None


def rss_mib() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


# ---- the cars (spawned process) --------------------------------------------------------------


def drive_cars(
    endpoint: str, cars: int, rate_hz: float, duration_s: float, marks_s: list[float], out: Any
) -> None:
    """N loops on one zenoh peer, ticked round-robin; reports figures through `out`."""
    from phone_side.car.advisor_link import ZenohLink
    from phone_side.car.cameras import CameraFrame
    from phone_side.car.control_loop import ControlLoop
    from phone_side.car.settings import DriveSettings
    from shared import Instruction, MonotonicClock, ProtocolError, decode_as, open_session

    clock = MonotonicClock()
    image = np.random.default_rng(0).integers(40, 200, (160, 320, 3), dtype=np.uint8)

    class Camera:
        def __init__(self) -> None:
            self.index = 0

        def latest(self) -> CameraFrame:
            self.index += 1
            return CameraFrame(image, clock.now_ns(), self.index)

        def close(self) -> None:
            pass

    class Action:
        steering, throttle, command = 0.0, 0.5, Command.MIDDLE

    class Policy:
        def act(self, image_rgb: np.ndarray, instruction: Command | None) -> Action:
            return Action()

    class Actuator:
        def apply(self, steering: float, throttle: float) -> None:
            pass

        def halt(self) -> None:
            pass

        def close(self) -> None:
            pass

    class AgeLink:
        def __init__(self, link: ZenohLink) -> None:
            self.link = link
            self.ages_ns: list[int] = []

        def offer_frame(self, job: Any) -> bool:
            return self.link.offer_frame(job)

        def offer_telemetry(self, telemetry: Any) -> None:
            self.link.offer_telemetry(telemetry)

        def poll_instructions(self) -> list[bytes]:
            payloads = self.link.poll_instructions()
            now_ns = clock.now_ns()
            for payload in payloads:
                with contextlib.suppress(ProtocolError):  # the cache counts those
                    self.ages_ns.append(now_ns - decode_as(payload, Instruction).t_capture_ns)
            return payloads

        def poll_controls(self) -> list[bytes]:
            return self.link.poll_controls()

    config = SessionConfig(mode="peer", listen=("tcp/127.0.0.1:0",), connect=(endpoint,))
    rss: list[float] = []
    with open_session(config) as session:
        names = [f"car-{i:03d}" for i in range(cars)]
        links = [ZenohLink(session, name, jpeg_quality=80) for name in names]
        age_links = [AgeLink(link) for link in links]
        loops = [
            ControlLoop(
                DriveSettings(rate_hz=rate_hz, advise_hz=rate_hz, max_missed_deadlines=0),
                vehicle=name,
                camera=Camera(),
                actuator=Actuator(),
                policy=Policy(),
                clock=clock,
                link=age_link,
            )
            for name, age_link in zip(names, age_links, strict=True)
        ]
        deadline = time.monotonic() + 20
        while not all(link.advisor_present for link in links):
            if time.monotonic() > deadline:
                raise TimeoutError("the server did not match the cars")
            time.sleep(0.01)
        out.put({"ready": True})
        period_s = 1.0 / rate_hz
        t0 = time.monotonic()
        rounds, late_rounds = 0, 0
        marks = list(marks_s)
        while (elapsed := time.monotonic() - t0) < duration_s:
            if marks and elapsed >= marks[0]:
                rss.append(rss_mib())
                marks.pop(0)
            for loop in loops:
                loop.tick()
            rounds += 1
            delay = t0 + rounds * period_s - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                late_rounds += 1
        rss.append(rss_mib())
        figures = {
            "rounds": rounds,
            "late_rounds": late_rounds,
            "ages_ns": [link.ages_ns for link in age_links],
            "rejected": sum(sum(loop.cache.rejected.values()) for loop in loops),
            "accepted": sum(loop.cache.accepted for loop in loops),
            "frames_published": sum(link.frames_published for link in links),
            "publisher_busy": sum(loop.publisher_busy for loop in loops),
            "encode_failures": sum(link.encode_failures + link.invalid_frames for link in links),
            "stopped_ticks": sum(loop.ticks_by_mode[Mode.STOPPED] for loop in loops),
            "rss_mib": rss,
        }
        for link in links:
            link.close()
    out.put(figures)


# ---- the bench -------------------------------------------------------------------------------


def run(cars: int, duration_s: float, backend_s: float, rate_hz: float) -> dict[str, Any]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config = ServerConfig(
        backend="oracle",
        session=SessionConfig(mode="peer", listen=(endpoint,)),
        http=None,
        max_concurrency=max(8, 2 * cars),
        timeout_s=max(5.0, 4 * backend_s),
    )
    warmup_s = min(60.0, duration_s / 4)
    marks_s = [warmup_s, warmup_s + (duration_s - warmup_s) / 2]
    context = multiprocessing.get_context("spawn")
    results = context.Queue()
    server_rss: list[float] = []
    with AdvisorServer(config, backend=SleepBackend(backend_s)) as server:
        rss_at_start = rss_mib()
        process = context.Process(
            target=drive_cars, args=(endpoint, cars, rate_hz, duration_s, marks_s, results)
        )
        process.start()
        results.get(timeout=120)  # the cars are matched: the clock starts
        t0 = time.monotonic()
        stop = threading.Event()
        for index, mark in enumerate(marks_s):
            stop.wait(max(0.0, t0 + mark - time.monotonic()))
            server_rss.append(rss_mib())
            if index == 0:
                received_at_warmup = server.stats.frames_received.get()
                instructions_at_warmup = sum(server.stats.instructions.by_label("command").values())
        outcome = results.get(timeout=duration_s + 120)
        elapsed_s = time.monotonic() - t0
        server_rss.append(rss_mib())
        process.join(timeout=30)
        instructions = sum(server.stats.instructions.by_label("command").values())
        dropped = server.stats.frames_dropped.by_label("reason")
        backend_errors = sum(server.stats.backend_errors.by_label("reason").values())
        received = server.stats.frames_received.get()
    per_vehicle = [percentiles_ms(ages) for ages in outcome["ages_ns"] if ages]
    all_ages = np.concatenate([np.asarray(a, dtype=np.int64) for a in outcome["ages_ns"] if a])
    overall = percentiles_ms(all_ages)
    steady_s = elapsed_s - warmup_s
    errors = {
        "backend_errors": int(backend_errors),
        "frames_dropped_invalid": int(sum(v for r, v in dropped.items() if r != "superseded")),
        "car_rejected": outcome["rejected"],
        "car_encode_failures": outcome["encode_failures"],
        "car_stopped_ticks": outcome["stopped_ticks"],
    }
    figures: dict[str, Any] = {
        "cars": cars,
        "duration_s": round(elapsed_s, 1),
        "warmup_s": warmup_s,
        "backend_s": backend_s,
        "rate_hz": rate_hz,
        "frames_received": int(received),
        "instructions": int(instructions),
        "instructions_per_s": round(instructions / elapsed_s, 1),
        "instructions_per_s_after_warmup": round(
            (instructions - instructions_at_warmup) / steady_s, 1
        ),
        "frames_per_s_after_warmup": round((received - received_at_warmup) / steady_s, 1),
        "superseded": int(dropped.get("superseded", 0)),
        "age_p50_ms_median_vehicle": round(float(np.median([v["p50_ms"] for v in per_vehicle])), 1),
        "age_p99_ms_median_vehicle": round(float(np.median([v["p99_ms"] for v in per_vehicle])), 1),
        "age_p99_ms_worst_vehicle": round(max(v["p99_ms"] for v in per_vehicle), 1),
        "age_p50_ms_all": round(overall["p50_ms"], 1),
        "age_p99_ms_all": round(overall["p99_ms"], 1),
        "answers_read_by_cars": int(overall["n"]),
        "car_rounds": outcome["rounds"],
        "car_late_rounds": outcome["late_rounds"],
        "errors": errors,
        "server_rss_mib": [round(rss_at_start, 1), *(round(v, 1) for v in server_rss)],
        "car_rss_mib": [round(v, 1) for v in outcome["rss_mib"]],
    }
    server_growth = server_rss[-1] - server_rss[0]
    car_growth = outcome["rss_mib"][-1] - outcome["rss_mib"][0]
    figures["server_rss_growth_mib"] = round(server_growth, 1)
    figures["car_rss_growth_mib"] = round(car_growth, 1)
    figures["targets_met"] = {
        "flat_memory": bool(max(server_growth, car_growth) < GROWTH_LIMIT_MIB),
        "age_p99_below_2x_backend": bool(figures["age_p99_ms_worst_vehicle"] < 2000 * backend_s),
        "no_errors": not any(errors.values()),
    }
    return figures


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cars", type=int, default=50)
    parser.add_argument("--duration", type=float, default=600.0, help="seconds (600)")
    parser.add_argument("--backend-s", type=float, default=0.5, help="backend latency (0.5)")
    parser.add_argument("--rate-hz", type=float, default=10.0, help="car loop rate (10)")
    add_json_flag(parser)
    args = parser.parse_args()
    figures = run(args.cars, args.duration, args.backend_s, args.rate_hz)
    rows = [
        ("instructions/s", figures["instructions_per_s"], "", ""),
        ("instructions/s after warm-up", figures["instructions_per_s_after_warmup"], "", ""),
        ("frames received/s after warm-up", figures["frames_per_s_after_warmup"], "", ""),
        ("frames dropped as superseded", figures["superseded"], "", ""),
        ("answer age p50 (median vehicle), ms", figures["age_p50_ms_median_vehicle"], "", ""),
        ("answer age p99 (median vehicle), ms", figures["age_p99_ms_median_vehicle"], "", ""),
        (
            "answer age p99 (worst vehicle), ms",
            figures["age_p99_ms_worst_vehicle"],
            f"< {2000 * args.backend_s:.0f}",
            figures["targets_met"]["age_p99_below_2x_backend"],
        ),
        ("errors", figures["errors"], "all 0", figures["targets_met"]["no_errors"]),
        (
            "server RSS MiB (t0 / warm-up / middle / end)",
            " / ".join(str(v) for v in figures["server_rss_mib"]),
            f"growth {figures['server_rss_growth_mib']} < 19.1",
            figures["targets_met"]["flat_memory"],
        ),
        (
            "car process RSS MiB (warm-up / middle / end)",
            " / ".join(str(v) for v in figures["car_rss_mib"]),
            f"growth {figures['car_rss_growth_mib']} < 19.1",
            figures["targets_met"]["flat_memory"],
        ),
        ("car rounds late (all cars ticked)", figures["car_late_rounds"], "", ""),
    ]
    print_table(
        f"soak: {args.cars} cars x {args.rate_hz:g} Hz for {figures['duration_s']} s, backend "
        f"{args.backend_s:g} s, warm-up {figures['warmup_s']:g} s",
        ("figure", "value", "target", "met"),
        rows,
    )
    emit_json(args, figures)
    return 0 if all(figures["targets_met"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
