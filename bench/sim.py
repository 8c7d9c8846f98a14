"""Simulator speed: steps per second (kinematics + contact check + 320x160 TinyRenderer frame)
on one core, and the time to collect a training dataset (60 routes of S010 + empty by default).

    python -m bench.sim [--steps 600] [--routes 60] [--json]

With --json the last line of output is one JSON object with every figure.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from bench.report import add_json_flag, emit_json
from phone_side.lab.sim.collect import collect
from phone_side.lab.sim.expert import Expert
from phone_side.lab.sim.hallway_sim import HallwaySim

SCENARIOS = ("S010", "zigzag", "zigzag-backlight", "moving-car-ped")


def step_rate(scenario: str, steps: int, width: int, height: int) -> dict[str, float]:
    """Drive the oracle expert for `steps` steps; time sim.step() alone, in wall-clock and in
    this process's CPU time (the fairer one-core figure on a busy machine)."""
    durations_s: list[float] = []
    cpu_s = 0.0
    with HallwaySim(scenario, width=width, height=height) as sim:
        seed = 0
        while len(durations_s) < steps:
            sim.reset(seed)
            expert = Expert(sim, plan="oracle")
            done = False
            while not done and len(durations_s) < steps:
                steering, throttle, _ = expert.act()
                t0, c0 = time.perf_counter(), time.process_time()
                done = sim.step(steering, throttle).done
                durations_s.append(time.perf_counter() - t0)
                cpu_s += time.process_time() - c0
            seed += 1
    return {
        "steps_per_s": len(durations_s) / sum(durations_s),
        "steps_per_cpu_s": len(durations_s) / cpu_s,
        "p50_ms": statistics.median(durations_s) * 1e3,
        "p95_ms": sorted(durations_s)[int(0.95 * len(durations_s))] * 1e3,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=600, help="steps timed per scenario")
    parser.add_argument("--routes", type=int, default=60, help="routes to collect (0: skip)")
    add_json_flag(parser)
    args = parser.parse_args()

    steps: dict[str, dict[str, float]] = {}
    figures: dict[str, object] = {"step": steps}
    print(
        f"{'scenario':18s} {'size':>8s} {'steps/s':>8s} {'per cpu-s':>9s} {'p50 ms':>7s} "
        f"{'p95 ms':>7s}"
    )
    for scenario in SCENARIOS:
        for width, height in ((320, 160), (160, 80)):
            r = step_rate(scenario, args.steps, width, height)
            steps[f"{scenario}@{width}x{height}"] = r
            print(
                f"{scenario:18s} {width:>4d}x{height:<3d} {r['steps_per_s']:8.1f} "
                f"{r['steps_per_cpu_s']:9.1f} {r['p50_ms']:7.2f} {r['p95_ms']:7.2f}"
            )
    if args.routes > 0:
        with tempfile.TemporaryDirectory(prefix="codriver-bench-") as tmp:
            summary = collect(Path(tmp), ["S010", "empty"], args.routes, progress=False)
        figures["collect"] = {
            "routes": summary.written,
            "frames": summary.frames,
            "failed": len(summary.failed),
            "seconds": summary.seconds,
            "frames_per_s": summary.frames / summary.seconds,
        }
        print(
            f"\ncollect {summary.written} routes (S010 + empty, 320x160 JPEG): "
            f"{summary.seconds:.1f} s, {summary.frames} frames "
            f"({summary.frames / summary.seconds:.0f} frames/s), "
            f"{len(summary.failed)} failed"
        )
    emit_json(args, figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
