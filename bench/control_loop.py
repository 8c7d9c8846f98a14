"""Benchmark the car's control loop on each policy runtime: per-tick time split into preprocess /
policy / rest, and the achieved loop rate, for a policy file (the shipped default unless
`--policy`) on PyTorch and the same policy exported to ONNX Runtime, each judging a frame once,
with the mirrored decision (`--mirror decision`, a policy deciding from the layout) and with
its mirror image (`--mirror average`), in one run.

The loop runs paced in real time, exactly as `codriver-car drive` runs it, with a synthetic
camera (fresh frames of the policy's camera-profile input size), an actuator that does
nothing, and a real zenoh link on an isolated session with a subscriber that stands in for the
advisor (it never answers), so frames are JPEG-encoded and published on the link's worker
thread at the advise rate, as when driving. Rounds alternate between the runtimes, so both see
the same machine load; the ratios compare them within this run.

    python -m bench.control_loop [--policy MODEL.pt] [--ticks 300] [--rounds 2] [--rate 30]
                                 [--threads 1] [--json]
"""

from __future__ import annotations

import argparse
import logging
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.report import add_json_flag, emit_json, print_table
from phone_side.car.advisor_link import ZenohLink
from phone_side.car.cameras import CameraFrame
from phone_side.car.control_loop import ControlLoop, Policy, TickReport
from phone_side.car.policy.checkpoint import load_checkpoint
from phone_side.car.policy.files import DEFAULT_MODEL_PATH
from phone_side.car.policy.load import load_policy
from phone_side.car.settings import DriveSettings, Mirror
from phone_side.lab.training.export import export_policy
from shared import Clock, Keys, Mode, MonotonicClock, SessionConfig, open_session, undeclare

PARTS = ("preprocess", "policy", "rest", "tick")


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

    def halt(self) -> None:
        pass

    def close(self) -> None:
        pass


def drive(
    policy: Policy, link: ZenohLink, hw: tuple[int, int], rate: float, ticks: int
) -> dict[str, Any]:
    """Ticks of one loop on `policy` after a warm-up: their reports, rate and misses."""
    clock = MonotonicClock()
    loop = ControlLoop(
        # Nobody answers here, so allow many frames in flight: frames then flow at the
        # default advise rate and their encoding competes for the CPU as when driving.
        # The deadline watchdog is off: a stopped car skips the policy, and we time it.
        DriveSettings(rate_hz=rate, inflight=64, max_missed_deadlines=0),
        vehicle="bench",
        camera=SyntheticCamera(clock, hw),
        actuator=NullActuator(),
        policy=policy,
        clock=clock,
        link=link,
    )
    loop.run(threading.Event(), max_ticks=20)  # warm-up
    reports: list[TickReport] = []
    start_s = time.monotonic()
    loop.run(threading.Event(), max_ticks=ticks, on_tick=reports.append)
    return {
        "reports": reports,
        "seconds": time.monotonic() - start_s,
        "missed": loop.deadlines_missed,
    }


def summarize(runs: list[dict[str, Any]], rate: float) -> dict[str, Any]:
    reports = [report for run in runs for report in run["reports"]]
    parts: dict[str, list[int]] = {part: [] for part in PARTS}
    for report in reports:
        t = report.times
        parts["preprocess"].append(t.preprocess_ns)
        parts["policy"].append(t.policy_ns)
        parts["rest"].append(t.total_ns - t.preprocess_ns - t.policy_ns)
        parts["tick"].append(t.total_ns)
    figures: dict[str, Any] = {
        "ticks": len(reports),
        "achieved_hz": round(len(reports) / sum(run["seconds"] for run in runs), 2),
        "target_hz": rate,
        "deadlines_missed": sum(run["missed"] for run in runs),
        "stopped_ticks": sum(r.decision.mode is Mode.STOPPED for r in reports),
    }
    for part, values_ns in parts.items():
        values_ms = np.asarray(values_ns, dtype=np.float64) / 1e6
        figures[f"{part}_p50_ms"] = round(float(np.percentile(values_ms, 50)), 3)
        figures[f"{part}_p99_ms"] = round(float(np.percentile(values_ms, 99)), 3)
    return figures


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=300, help="ticks per runtime")
    parser.add_argument("--rounds", type=int, default=2, help="alternations of the runtimes")
    parser.add_argument("--rate", type=float, default=30.0)
    parser.add_argument("--threads", type=int, default=1, help="policy threads (drive's default)")
    parser.add_argument(
        "--policy", type=Path, default=DEFAULT_MODEL_PATH, help="model file (.pt) to drive"
    )
    add_json_flag(parser)
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)

    mirrors: dict[str, Mirror] = {"": "off", " mirrored": "average"}
    if load_checkpoint(args.policy).model_config.decide_from == "layout":
        mirrors[" decision"] = "decision"
    with tempfile.TemporaryDirectory() as tmp:
        exports = {  # an ONNX file bakes its decision in: one export for each
            mirrored: export_policy(
                args.policy, "onnx", Path(tmp) / f"{mirrored}.onnx", mirror_decision=mirrored
            )
            for mirrored in {mirror == "decision" for mirror in mirrors.values()}
        }
        parity = max(diff for _, diff in exports.values())
        policies = {  # each runtime judging a frame once, and mirrored (--mirror)
            f"{runtime}{suffix}": load_policy(
                args.policy if runtime == "torch" else exports[mirror == "decision"][0],
                threads=args.threads,
                mirror=mirror,
            )
            for runtime in ("torch", "onnx")
            for suffix, mirror in mirrors.items()
        }
    profile = policies["torch"].profile
    hw = profile.input_hw or (profile.out_height, profile.out_width)
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in policies}
    per_round = max(1, args.ticks // args.rounds)
    with open_session(SessionConfig(mode="peer")) as session, ZenohLink(session, "bench") as link:
        advisor = session.declare_subscriber(Keys().frame("bench"), lambda sample: None)
        for _ in range(args.rounds):
            for name, policy in policies.items():
                runs[name].append(drive(policy, link, hw, args.rate, per_round))
        frames_published = link.frames_published
        undeclare(advisor)
    result: dict[str, Any] = {
        "policy": str(args.policy.name),
        "onnx_parity_max_abs_diff": parity,
        "camera_hw": list(hw),
        "profile": profile.name,
        "threads": args.threads,
        "frames_published": frames_published,
        "runtimes": {name: summarize(runs[name], args.rate) for name in policies},
    }
    figures = result["runtimes"]
    for part in ("policy", "tick"):
        p50 = {name: runtime[f"{part}_p50_ms"] for name, runtime in figures.items()}
        result[f"onnx_over_torch_{part}_p50"] = round(p50["onnx"] / p50["torch"], 3)
        for suffix in mirrors:
            if suffix:  # e.g. torch_decision_over_once_tick_p50
                key = f"torch_{suffix.strip()}_over_once_{part}_p50"
                result[key] = round(p50[f"torch{suffix}"] / p50["torch"], 3)

    print(f"policy: {args.policy} (and its ONNX export, parity {parity:.2g})")
    print(f"camera {hw[1]}x{hw[0]} -> profile {profile.name}; {args.threads} policy thread(s)")
    rows = [
        [name, *(figures[f"{part}_{q}_ms"] for part in PARTS for q in ("p50", "p99")),
         figures["achieved_hz"], figures["deadlines_missed"]]
        for name, figures in result["runtimes"].items()
    ]  # fmt: skip
    header = ["runtime", *(f"{part} {q}" for part in PARTS for q in ("p50", "p99")), "Hz", "late"]
    print_table(f"tick times, ms ({per_round * args.rounds} ticks per runtime)", header, rows)
    ratios = "".join(
        f"; torch{suffix} / once: policy "
        f"{result[f'torch_{suffix.strip()}_over_once_policy_p50']:.2f}, tick "
        f"{result[f'torch_{suffix.strip()}_over_once_tick_p50']:.2f}"
        for suffix in mirrors
        if suffix
    )
    print(
        f"ONNX / torch, p50: policy {result['onnx_over_torch_policy_p50']:.2f}, "
        f"tick {result['onnx_over_torch_tick_p50']:.2f}{ratios}; "
        f"{frames_published} frames published"
    )
    emit_json(args, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
