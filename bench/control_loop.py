"""Benchmark the car's control loop: per-tick time split into preprocess / policy / rest, and
the achieved loop rate, for the default policy.

The loop runs paced in real time, exactly as `codriver-car drive` runs it, with a synthetic
camera (fresh frames of the policy's camera-profile input size), an actuator that does
nothing, and a real zenoh link on an isolated session (JPEG encoding and publishing on its
worker thread, as when driving). If the shipped default checkpoint does not exist yet, a
freshly initialised policy of the default size stands in, and the output says so.

    python bench/control_loop.py [--ticks 300] [--rate 30] [--threads 1] [--json]
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.report import add_json_flag, emit_json
from phone_side.car.advisor_link import ZenohLink
from phone_side.car.cameras import CameraFrame
from phone_side.car.control_loop import ControlLoop, TickReport
from phone_side.car.settings import DriveSettings
from shared import Clock, Mode, MonotonicClock, SessionConfig, open_session


class SyntheticCamera:
    """A camera whose newest frame is always fresh: one of a few noise images, stamped now."""

    def __init__(self, clock: Clock, hw: tuple[int, int]) -> None:
        rng = np.random.default_rng(0)
        self._images = [rng.integers(0, 256, (*hw, 3), dtype=np.uint8) for _ in range(4)]
        self._clock = clock
        self._index = 0

    def latest(self) -> CameraFrame:
        self._index += 1
        image = self._images[self._index % len(self._images)]
        return CameraFrame(image, self._clock.now_ns(), self._index)

    def close(self) -> None:
        pass


class NullActuator:
    def apply(self, steering: float, throttle: float) -> None:
        pass

    def close(self) -> None:
        pass


def load_default_policy(threads: int) -> tuple[Any, str]:
    from phone_side.car.policy.checkpoint import Checkpoint, save_checkpoint
    from phone_side.car.policy.inference import DEFAULT_MODEL_PATH, DrivingPolicy
    from phone_side.car.policy.model import PolicyNet
    from phone_side.car.policy.vit import ViTConfig

    if DEFAULT_MODEL_PATH.is_file():
        return DrivingPolicy.load(None, threads=threads), f"default checkpoint {DEFAULT_MODEL_PATH}"
    import tempfile

    cfg = ViTConfig()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fresh.pt"
        save_checkpoint(path, Checkpoint(cfg, "sim", PolicyNet(cfg).state_dict()))
        policy = DrivingPolicy.load(path, threads=threads)
    return policy, (
        f"freshly initialised policy of the default size (no {DEFAULT_MODEL_PATH.name} yet; "
        f"ViT dim {cfg.dim} depth {cfg.depth} heads {cfg.heads})"
    )


def percentile_ms(values_ns: list[int], q: float) -> float:
    return float(np.percentile(np.asarray(values_ns, dtype=np.float64), q)) / 1e6


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=300)
    parser.add_argument("--rate", type=float, default=30.0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (drive's default)")
    add_json_flag(parser)
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)

    policy, policy_note = load_default_policy(args.threads)
    hw = policy.profile.input_hw or (policy.profile.out_height, policy.profile.out_width)
    clock = MonotonicClock()
    reports: list[TickReport] = []
    with open_session(SessionConfig(mode="peer")) as session, ZenohLink(session, "bench") as link:
        loop = ControlLoop(
            # Nobody answers here, so allow many frames in flight: frames then flow at the
            # default advise rate and their encoding competes for the CPU as when driving.
            # The deadline watchdog is off: a stopped car skips the policy, and we time it.
            DriveSettings(rate_hz=args.rate, inflight=64, max_missed_deadlines=0),
            vehicle="bench",
            camera=SyntheticCamera(clock, hw),
            actuator=NullActuator(),
            policy=policy,
            clock=clock,
            link=link,
        )
        loop.run(threading.Event(), max_ticks=20)  # warm-up
        start_s = time.monotonic()
        loop.run(threading.Event(), max_ticks=args.ticks, on_tick=reports.append)
        elapsed_s = time.monotonic() - start_s
        frames_published = link.frames_published

    parts: dict[str, list[int]] = {"preprocess": [], "policy": [], "rest": [], "tick": []}
    for report in reports:
        t = report.times
        parts["preprocess"].append(t.preprocess_ns)
        parts["policy"].append(t.policy_ns)
        parts["rest"].append(t.total_ns - t.preprocess_ns - t.policy_ns)
        parts["tick"].append(t.total_ns)
    result: dict[str, Any] = {
        "policy": policy_note,
        "camera_hw": list(hw),
        "profile": policy.profile.name,
        "threads": args.threads,
        "ticks": len(reports),
        "target_hz": args.rate,
        "achieved_hz": round(len(reports) / elapsed_s, 2),
        "deadlines_missed": loop.deadlines_missed,
        "frames_published": frames_published,
        "stopped_ticks": sum(r.decision.mode is Mode.STOPPED for r in reports),
    }
    for name, values in parts.items():
        result[f"{name}_p50_ms"] = round(percentile_ms(values, 50), 3)
        result[f"{name}_p99_ms"] = round(percentile_ms(values, 99), 3)

    print(f"policy: {policy_note}")
    print(f"camera {hw[1]}x{hw[0]} -> profile {policy.profile.name}; torch threads {args.threads}")
    print(f"{'part':<12}{'p50 ms':>10}{'p99 ms':>10}")
    for name in parts:
        print(f"{name:<12}{result[f'{name}_p50_ms']:>10.2f}{result[f'{name}_p99_ms']:>10.2f}")
    print(
        f"loop rate: {result['achieved_hz']:.1f} Hz achieved of {args.rate:g} Hz target; "
        f"{result['deadlines_missed']} deadlines missed in {len(reports)} ticks; "
        f"{frames_published} frames published; {result['stopped_ticks']} ticks stopped"
    )
    emit_json(args, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
