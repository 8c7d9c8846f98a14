"""Benchmark the cost of `--rerun`: a control loop's tick with the live view as its tick hook,
against the same loop with no hook, in one run.

The loop has a synthetic camera of 320x160 frames carrying a simulator-like pose, a policy
that answers at once, and advice held (so every series has points); an advisor answer is
accepted every tenth tick. Two ways, as the commands run it:

- live (`drive`, `demo`): paced at the rate; the hook drops ticks rather than wait;
- fast (`eval`): unpaced, the view's `block` on, so a tick waits for the view when it lags.

Each figure is per tick: the tick with its hook (p50, p99), the hook call alone (p50), and the
CPU of the whole process (the view's thread and rerun's own included) divided by the ticks,
recording to an .rrd.

    python -m bench.rerun_view [--ticks 300] [--rate 30] [--jpeg-quality 80] [--json]
"""

from __future__ import annotations

import argparse
import logging
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from bench.control_loop import NullActuator
from bench.report import add_json_flag, emit_json, print_table
from phone_side.car.cameras import CameraFrame
from phone_side.car.control_loop import ControlLoop, TickReport
from phone_side.car.instruction_cache import Held
from phone_side.car.rerun_view import RerunView
from phone_side.car.settings import DriveSettings
from shared import Clock, Command, Instruction, ManualClock

HW = (160, 320)


@dataclass(frozen=True)
class Action:
    steering: float
    throttle: float
    command: Command


class Policy:
    def act(self, image_rgb: np.ndarray, instruction: Command | None) -> Action:
        return Action(0.1, 0.6, instruction or Command.MIDDLE)


class Camera:
    """Fresh frames of smooth, lightly noisy images (a render compresses like these), more
    distinct ones than the view sends at once (no batch compresses repeats), with a pose that
    moves 3 cm a frame."""

    def __init__(self, clock: Clock) -> None:
        rng = np.random.default_rng(0)
        ramp = np.linspace(40, 220, HW[1])[None, :, None] + np.linspace(0, 30, HW[0])[:, None, None]
        self._images = [
            np.clip(ramp + rng.normal(0, 6, (*HW, 3)), 0, 255).astype(np.uint8) for _ in range(97)
        ]
        self._clock = clock
        self._index = 0

    def latest(self) -> CameraFrame:
        self._index += 1
        meta = {"x_m": 0.03 * self._index, "y_m": 0.0, "scenario": "bench", "seed": 0}
        image = self._images[self._index % len(self._images)]
        return CameraFrame(image, self._clock.now_ns(), self._index, meta)

    def close(self) -> None:
        pass


def answer(seq: int) -> Instruction:
    return Instruction(
        vehicle="bench", frame_seq=seq, t_capture_ns=0, command=Command.LEFT, confidence=0.9,
        backend="bench", model="bench", server="bench", t_server_recv_ns=0, t_server_done_ns=1,
        reasoning="the left side is free",
    )  # fmt: skip


def run(
    ticks: int, rate: float, hook: Callable[[TickReport], None] | None, paced: bool
) -> tuple[np.ndarray, np.ndarray, float]:
    """Tick times with the hook and the hook's own (ns), and the process CPU seconds, closing
    the hook included."""
    clock = ManualClock()
    loop = ControlLoop(
        DriveSettings(rate_hz=rate, max_missed_deadlines=0), vehicle="bench",
        camera=Camera(clock), actuator=NullActuator(), policy=Policy(), clock=clock,
    )  # fmt: skip
    held = Held(Command.LEFT, 1, 0)
    period_ns = round(1e9 / rate)
    times = np.empty(ticks, dtype=np.int64)
    hook_times = np.zeros(ticks, dtype=np.int64)
    cpu_start = time.process_time()
    next_s = time.monotonic()
    for i in range(ticks):
        start = time.perf_counter_ns()
        report = loop.tick()
        # The loop has no advisor here: the advice held and an answer now and then are put in
        # the report, as a link would have them.
        report = replace(report, held=held, instruction_age_s=0.1 + 0.01 * (i % 30),
                         answers=(answer(i),) if i % 10 == 0 else ())  # fmt: skip
        if hook is not None:
            hook_start = time.perf_counter_ns()
            hook(report)
            hook_times[i] = time.perf_counter_ns() - hook_start
        times[i] = time.perf_counter_ns() - start
        clock.advance_ns(period_ns)
        if paced:
            next_s += 1.0 / rate
            time.sleep(max(0.0, next_s - time.monotonic()))
    if isinstance(hook, RerunView):
        hook.close()
    return times, hook_times, time.process_time() - cpu_start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=300, help="ticks per configuration")
    parser.add_argument("--rate", type=float, default=30.0)
    parser.add_argument("--jpeg-quality", type=int, default=80, help="0: raw frames")
    add_json_flag(parser)
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    figures: dict[str, Any] = {"frame": f"{HW[1]}x{HW[0]}", "jpeg_quality": args.jpeg_quality}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for way, paced in (("live", True), ("fast", False)):
            run(30, args.rate, None, paced=False)  # warm-up
            base, _, base_cpu = run(args.ticks, args.rate, None, paced)
            path = Path(tmp) / f"{way}.rrd"
            view = RerunView(str(path), jpeg_quality=args.jpeg_quality, block=not paced)
            with_view, hook, view_cpu = run(args.ticks, args.rate, view, paced)
            result = {
                "no_view_p50_us": float(np.percentile(base, 50)) / 1e3,
                "view_p50_us": float(np.percentile(with_view, 50)) / 1e3,
                "view_p99_us": float(np.percentile(with_view, 99)) / 1e3,
                "hook_p50_us": float(np.percentile(hook, 50)) / 1e3,
                "no_view_cpu_us": base_cpu / args.ticks * 1e6,
                "view_cpu_us": view_cpu / args.ticks * 1e6,
                "dropped": view.dropped,
                "rrd_bytes_per_tick": path.stat().st_size / args.ticks,
            }
            result["p50_ratio"] = result["view_p50_us"] / result["no_view_p50_us"]
            figures[way] = result
            rows.append([way, *result.values()])
    header = ["way", "no view p50", "view p50", "view p99", "hook p50", "no view CPU", "view CPU",
              "dropped", "rrd B/tick", "p50 ratio"]  # fmt: skip
    print_table(f"per tick, µs ({args.ticks} ticks each, {figures['frame']} frames)", header, rows)
    emit_json(args, figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
