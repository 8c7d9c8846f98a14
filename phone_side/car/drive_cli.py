"""`codriver-car drive`: drive a car (or the simulator) with the policy and, optionally, the
advisor. On the simulator each episode restarts the scenario with the next seed and its
outcome is printed; `--episodes 0` drives until stopped (Ctrl-C)."""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import threading
import time
from collections.abc import Iterator, Sequence
from typing import Any

from phone_side.car.async_logging import queued_logging
from phone_side.car.control_loop import ControlLoop, LoopConfig, Policy, TickReport
from phone_side.car.platforms import Platform, PlatformKind, add_platform_args, build_platform
from phone_side.car.recorder import Recorder
from phone_side.car.watchdog import WatchdogConfig
from shared import (
    CodriverError,
    Command,
    Keys,
    MonotonicClock,
    add_session_args,
    open_session,
    session_config_from_args,
)

log = logging.getLogger(__name__)
STATUS_EVERY_S = 5.0


def register(
    subparsers: Any, platforms: Sequence[PlatformKind] = (), default: str = "dry-run"
) -> None:
    """Add `drive`; `platforms` are kinds from outside the runtime (the lab's simulator)."""
    parser = subparsers.add_parser(
        "drive",
        help="drive with the policy (and the advisor)",
        description=__doc__,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    add_platform_args(parser, platforms, default)
    add_loop_args(parser)
    parser.add_argument(
        "--advisor", choices=("server", "none"), default="server",
        help="send frames to an advisor server, or drive with no advisor at all",
    )  # fmt: skip
    parser.add_argument("--episodes", type=int, default=1, help="sim episodes; 0 = until stopped")
    parser.add_argument(
        "--policy", metavar="PATH", help="policy checkpoint; unset: the shipped default"
    )
    parser.add_argument(
        "--threads", type=int, default=1,
        help="torch threads for the policy (1: the loop shares the cores with the camera, "
        "the frame encoder and the simulator; more threads spin against them)",
    )  # fmt: skip
    parser.add_argument("--record", metavar="DIR", help="also record the drive as routes here")
    parser.add_argument(
        "--label", type=Command, choices=list(Command), default=Command.MIDDLE,
        help="route label of recorded routes",
    )  # fmt: skip
    add_session_args(parser, mode="peer")
    parser.set_defaults(func=run)


def add_loop_args(parser: argparse.ArgumentParser) -> None:
    """The control loop's flags, shared by `drive` and `record`."""
    group = parser.add_argument_group("control loop")
    group.add_argument("--vehicle", default="car-1", help="vehicle id on the wire")
    group.add_argument("--prefix", default="codriver", help="zenoh key prefix (codriver)")
    group.add_argument("--rate", type=float, default=30.0, help="control rate, Hz")
    group.add_argument("--telemetry-hz", type=float, default=5.0, help="telemetry rate, Hz")
    group.add_argument("--advise-hz", type=float, default=10.0, help="most frames/s to advisor")
    group.add_argument("--inflight", type=int, default=1, help="most unanswered frames at once")
    group.add_argument(
        "--max-age", type=float, default=2.0, metavar="S", help="instruction max age"
    )
    group.add_argument(
        "--jpeg-quality", type=int, default=80, metavar="Q", help="frame JPEG quality"
    )
    group.add_argument(
        "--fallback-throttle-scale", type=float, default=1.0, metavar="F",
        help="throttle factor while no fresh instruction is held",
    )  # fmt: skip
    group.add_argument("--max-throttle", type=float, default=1.0, metavar="T", help="throttle cap")
    group.add_argument(
        "--full-speed-age", type=float, metavar="S",
        help="advised by an instruction older than S, throttle x S / age (None: off)",
    )  # fmt: skip
    group.add_argument(
        "--camera-stall", type=float, default=0.5, metavar="S",
        help="stop when the newest frame is older than this",
    )  # fmt: skip
    group.add_argument(
        "--max-missed-deadlines", type=int, metavar="N",
        help="stop after N late ticks in a row (default 5; 0 = off; off on the simulator)",
    )  # fmt: skip


def loop_config_from_args(
    args: argparse.Namespace, platform: Platform, *, advise: bool
) -> LoopConfig:
    missed = args.max_missed_deadlines
    if missed is None:
        missed = 0 if platform.stepped else 5
    return LoopConfig(
        vehicle=args.vehicle,
        rate_hz=args.rate,
        telemetry_hz=args.telemetry_hz,
        advise_hz=args.advise_hz if advise else 0.0,
        inflight=args.inflight,
        max_age_s=args.max_age,
        fallback_throttle_scale=args.fallback_throttle_scale,
        max_throttle=args.max_throttle,
        full_speed_age_s=args.full_speed_age,
        watchdog=WatchdogConfig(max_missed_deadlines=missed, camera_stall_s=args.camera_stall),
    )


@contextlib.contextmanager
def open_link(args: argparse.Namespace, *, advise: bool) -> Iterator[Any]:
    """A ZenohLink when there is an advisor or any zenoh endpoint to talk to; else None."""
    wants_zenoh = advise or args.connect or args.listen or args.zenoh_config
    if not wants_zenoh:
        yield None
        return
    from phone_side.car.advisor_link import ZenohLink

    with (
        open_session(session_config_from_args(args)) as session,
        ZenohLink(
            session,
            args.vehicle,
            keys=Keys(args.prefix),
            jpeg_quality=args.jpeg_quality,
            subscribe_instructions=advise,
        ) as link,
    ):
        yield link


@contextlib.contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """Ctrl-C and SIGTERM set the event, so the drive ends cleanly (the car is stopped, files
    are closed); the previous handlers come back afterwards."""
    stop = threading.Event()
    previous = {
        signum: signal.signal(signum, lambda *_: stop.set())
        for signum in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        yield stop
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


class StatusLog:
    """Logs one status line every few seconds (from the tick hook: enqueue only)."""

    def __init__(self, loop: ControlLoop) -> None:
        self.loop = loop
        self._next_s = time.monotonic() + STATUS_EVERY_S

    def __call__(self, report: TickReport) -> None:
        if time.monotonic() < self._next_s:
            return
        self._next_s += STATUS_EVERY_S
        age = report.instruction_age_s
        cache = self.loop.cache
        log.info(
            "%s steer %+.2f throttle %.2f command %s age %s | %.1f Hz | "
            "instructions accepted %d rejected %s",
            report.decision.mode,
            report.decision.steering,
            report.decision.throttle,
            report.decision.command or "-",
            "-" if age is None else f"{age:.2f}s",
            self.loop.rate.hz,
            cache.accepted,
            dict(cache.rejected),
        )


def load_policy(args: argparse.Namespace) -> Policy:
    from phone_side.car.policy.inference import DrivingPolicy

    return DrivingPolicy.load(args.policy, threads=args.threads)  # type: ignore[no-any-return]


def run(args: argparse.Namespace) -> int:
    advise = args.advisor == "server"
    clock = MonotonicClock()
    try:
        policy = load_policy(args)
        with queued_logging(), contextlib.ExitStack() as stack:
            platform = build_platform(args, clock)
            stack.callback(platform.close)
            try:
                config = loop_config_from_args(args, platform, advise=advise)
            except ValueError as err:  # an out-of-range flag
                print(f"codriver-car drive: error: {err}")
                return 2
            link = stack.enter_context(open_link(args, advise=advise))
            recorder = None
            if args.record:
                recorder = Recorder(args.record, camera_profile=platform.camera_profile)
                stack.callback(recorder.close)
            loop = ControlLoop(
                config,
                camera=platform.camera,
                actuator=platform.actuator,
                policy=policy,
                clock=clock,
                link=link,
                recorder=recorder,
            )
            drive(loop, platform, args, recorder, stack.enter_context(stop_on_signals()))
    # One clear line for what a user can fix: a camera, a port, a model file, a scenario.
    except (CodriverError, OSError) as err:
        print(f"codriver-car drive: error: {err}")
        return 2
    return 0


def drive(
    loop: ControlLoop,
    platform: Platform,
    args: argparse.Namespace,
    recorder: Recorder | None,
    stop: threading.Event,
) -> None:
    status = StatusLog(loop)
    sim = platform.episodes
    if sim is None:
        if recorder is not None:
            recorder.start_route(args.label)
        loop.run(stop, on_tick=status)
        return
    episode = 0
    while not stop.is_set() and (args.episodes == 0 or episode < args.episodes):
        seed = args.seed + episode
        sim.reset(seed)
        loop.reset()
        if recorder is not None:
            recorder.start_route(args.label)
        ticks_before = dict(loop.ticks_by_mode)
        loop.run(stop, until=lambda: sim.done, on_tick=status)
        if recorder is not None:
            recorder.stop_route()
        modes = {m.value: loop.ticks_by_mode[m] - ticks_before[m] for m in loop.ticks_by_mode}
        print(episode_line(episode, seed, sim.outcome, modes), flush=True)
        episode += 1


def episode_line(episode: int, seed: int, outcome: Any, ticks_by_mode: dict[str, int]) -> str:
    modes = " ".join(f"{mode} {n}" for mode, n in ticks_by_mode.items())
    if outcome is None:
        return f"episode {episode} seed {seed}: interrupted (ticks: {modes})"
    return (
        f"episode {episode} seed {seed}: {outcome.kind} ({outcome.detail}) "
        f"at {outcome.t_s:.1f} s (ticks: {modes})"
    )
