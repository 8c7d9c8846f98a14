"""`codriver-car record`: a person drives with the keyboard and records labelled routes.

Press 1/2/3 to pick the route label, r to start and stop a route, q to quit (all keys are
listed at start). To record while the policy drives, use `codriver-car drive --record DIR`.
"""

from __future__ import annotations

import argparse
import contextlib
import threading
from collections.abc import Sequence
from typing import Any

from phone_side.car.async_logging import queued_logging
from phone_side.car.control_loop import ControlLoop
from phone_side.car.drive_cli import (
    RouteRecorder,
    add_car_args,
    open_car,
    settings_from_args,
    stop_on_signals,
)
from phone_side.car.platforms import Platform, PlatformKind, add_platform_args
from phone_side.car.teleop import HELP, Teleop, TeleopPolicy, TerminalKeys, read_keys_forever
from shared import CodriverError, Command, MonotonicClock, add_session_args


def register(
    subparsers: Any, platforms: Sequence[PlatformKind] = (), default: str = "dry-run"
) -> None:
    """Add `record`; `platforms` are kinds from outside the runtime (the lab's simulator)."""
    parser = subparsers.add_parser(
        "record",
        help="drive by keyboard and record labelled routes",
        description=__doc__,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "out", metavar="PATH",
        help="dataset folder to write routes into, or an MCAP file (PATH ending in .mcap)",
    )  # fmt: skip
    parser.add_argument(
        "--label", type=Command, choices=list(Command), default=Command.MIDDLE,
        help="route label until one is picked with 1/2/3",
    )  # fmt: skip
    add_platform_args(parser, platforms, default)
    add_car_args(parser, exclude=("policy", "threads"))  # the person drives
    add_session_args(parser, mode="peer")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    clock = MonotonicClock()
    teleop = Teleop(args.label)
    try:
        settings = settings_from_args(args, advise=False)
    except ValueError as err:  # an out-of-range flag
        print(f"codriver-car record: error: {err}")
        return 2
    try:
        with queued_logging(), contextlib.ExitStack() as stack:
            keys = stack.enter_context(TerminalKeys())
            policy = TeleopPolicy(teleop)
            loop, platform, recorder = open_car(
                stack, args, settings, clock, policy, advise=False, record=args.out, teleop=True
            )
            assert recorder is not None  # asked for, so made
            stop = stack.enter_context(stop_on_signals())

            def on_key_event(event: str) -> None:
                if event == "quit":
                    stop.set()
                elif recorder.recording:
                    recorder.stop_route()
                else:
                    recorder.start_route(teleop.label)

            reader = threading.Thread(
                target=read_keys_forever,
                args=(keys, teleop, stop, on_key_event),
                name="teleop-keys",
                daemon=True,
            )
            print(HELP, flush=True)
            reader.start()
            drive_until_quit(loop, platform, recorder, args.seed, stop)
            stop.set()
            reader.join(timeout=1.0)
    except (CodriverError, OSError) as err:
        print(f"codriver-car record: error: {err}")
        return 2
    print(f"recorded {len(recorder.routes_written)} routes into {args.out}")
    return 0


def drive_until_quit(
    loop: ControlLoop,
    platform: Platform,
    recorder: RouteRecorder,
    seed: int,
    stop: threading.Event,
) -> None:
    """Real car: drive until quit. Simulator: when an episode ends, the route ends with it and
    the scenario restarts with the next seed."""
    sim = platform.episodes
    if sim is None:
        loop.run(stop, on_tick=recorder)
        return
    while not stop.is_set():
        sim.reset(seed)
        loop.reset()
        loop.run(stop, until=lambda: sim.done, on_tick=recorder)
        recorder.stop_route()
        if sim.outcome is not None:
            print(f"episode seed {seed}: {sim.outcome.kind} ({sim.outcome.detail})", flush=True)
        seed += 1
