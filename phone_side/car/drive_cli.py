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
from collections.abc import Callable, Collection, Iterator, Sequence
from dataclasses import replace
from typing import Any, Protocol

from phone_side.car.advisor_link import ZenohLink
from phone_side.car.async_logging import queued_logging
from phone_side.car.control_loop import ControlLoop, Policy, TickReport
from phone_side.car.platforms import Platform, PlatformKind, add_platform_args, build_platform
from phone_side.car.recorder import Recorder
from phone_side.car.rerun_view import RerunView, add_rerun_arg, rerun_view
from phone_side.car.settings import DriveSettings
from shared import (
    DEFAULT_PREFIX,
    CodriverError,
    Command,
    Keys,
    MonotonicClock,
    add_session_args,
    add_setting_args,
    given_settings,
    open_session,
    session_config_from_args,
)

log = logging.getLogger(__name__)
STATUS_EVERY_S = 5.0
NO_ADVISOR_FIRST_S = 3.0  # say there is no advisor this soon after the start...
NO_ADVISOR_AGAIN_S = 30.0  # ...and again this often while there still is none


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
    add_car_args(parser)
    parser.add_argument(
        "--advisor", choices=("server", "none"), default="server",
        help="send frames to an advisor server, or drive with no advisor at all",
    )  # fmt: skip
    parser.add_argument("--episodes", type=int, default=1, help="sim episodes; 0 = until stopped")
    parser.add_argument(
        "--record", metavar="PATH",
        help="also record the drive: as dataset routes into a folder, or as MCAP when PATH ends "
        "in .mcap (Foxglove opens it)",
    )  # fmt: skip
    parser.add_argument(
        "--label", type=Command, choices=list(Command), default=Command.MIDDLE,
        help="route label of recorded routes",
    )  # fmt: skip
    add_rerun_arg(parser)
    add_session_args(parser, mode="peer")
    parser.set_defaults(func=run)


def add_car_args(parser: argparse.ArgumentParser, exclude: Collection[str] = ()) -> None:
    """The car's identity on the wire and its DriveSettings, shared by `drive` and `record`."""
    group = parser.add_argument_group("car")
    group.add_argument("--vehicle", default="car-1", help="vehicle id on the wire")
    group.add_argument("--prefix", default=DEFAULT_PREFIX, help="zenoh key prefix")
    add_setting_args(group, DriveSettings, exclude=exclude)


def settings_from_args(args: argparse.Namespace, *, advise: bool) -> DriveSettings:
    """The flags given over the defaults; no frames to an advisor unless `advise`."""
    settings = DriveSettings(**given_settings(DriveSettings, args))
    return settings if advise else replace(settings, advise_hz=0.0)


@contextlib.contextmanager
def open_link(args: argparse.Namespace, *, advise: bool, jpeg_quality: int) -> Iterator[Any]:
    """A ZenohLink when there is an advisor or any zenoh endpoint to talk to; else None."""
    wants_zenoh = advise or args.connect or args.listen or args.zenoh_config
    if not wants_zenoh:
        yield None
        return
    with (
        open_session(session_config_from_args(args)) as session,
        ZenohLink(
            session,
            args.vehicle,
            keys=Keys(args.prefix),
            jpeg_quality=jpeg_quality,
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


class RouteRecorder(Protocol):
    """Records routes as a tick hook: `Recorder` (dataset routes) or `McapLog` (MCAP)."""

    @property
    def recording(self) -> bool: ...
    @property
    def routes_written(self) -> list[str]: ...
    def start_route(self, label: Command) -> str: ...
    def stop_route(self) -> None: ...
    def close(self) -> None: ...
    def __call__(self, report: TickReport) -> None: ...


def open_recorder(path: str, *, vehicle: str, camera_profile: str, teleop: bool) -> RouteRecorder:
    """An MCAP log when `path` ends in .mcap, else a dataset recorder into the folder (both
    at their own JPEG quality, 90: recordings are kept for training and judging, unlike the
    frames to the advisor at `--jpeg-quality`)."""
    if path.endswith(".mcap"):
        from phone_side.car.mcap_log import McapLog

        commands = "teleop" if teleop else "policy"
        return McapLog(path, vehicle=vehicle, camera_profile=camera_profile, commands=commands)
    return Recorder(path, camera_profile=camera_profile)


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


class Presence(Protocol):
    """What AdvisorWatch reads of the link (ZenohLink has both)."""

    @property
    def advisor_present(self) -> bool: ...
    @property
    def connected(self) -> bool: ...


class AdvisorWatch:
    """Says when no advisor is there to answer (from the tick hook, at most once a second):
    first after NO_ADVISOR_FIRST_S, then every NO_ADVISOR_AGAIN_S, and when one appears.
    `where` names what the car dials, so the line says which endpoint is silent."""

    def __init__(
        self, link: Presence, where: str, now_s: Callable[[], float] = time.monotonic
    ) -> None:
        self.link = link
        self.where = where
        self._now_s = now_s
        self._next_check_s = now_s() + NO_ADVISOR_FIRST_S
        self._next_warning_s = self._next_check_s
        self.missing = False

    def __call__(self, report: TickReport | None = None) -> None:
        now_s = self._now_s()
        if now_s < self._next_check_s:
            return
        self._next_check_s = now_s + 1.0
        if self.link.advisor_present:
            if self.missing:
                log.info("advisor found %s: advice resumes", self.where)
            self.missing = False
            self._next_warning_s = now_s  # should it go again, say so at once
            return
        self.missing = True
        if now_s < self._next_warning_s:
            return
        if self.link.connected:
            why = f"connected {self.where}, but no advisor subscribes to this car's frames "
            why += "(same --prefix on both sides?)"
        else:
            why = f"nothing answers {self.where}"
        log.warning("no advisor: %s; driving on the policy alone", why)
        self._next_warning_s = now_s + NO_ADVISOR_AGAIN_S


def dialled(args: argparse.Namespace) -> str:
    """What the car's session reaches out to, for messages."""
    if args.connect:
        return "at " + ", ".join(args.connect)
    if args.zenoh_config:
        return f"through {args.zenoh_config}"
    return "on " + ", ".join(args.listen) if args.listen else "on this machine"


def load_policy(settings: DriveSettings) -> Policy:
    from phone_side.car.policy.load import load_car_policy

    return load_car_policy(settings)


def run(args: argparse.Namespace) -> int:
    advise = args.advisor == "server"
    clock = MonotonicClock()
    try:
        settings = settings_from_args(args, advise=advise)
    except ValueError as err:  # an out-of-range flag
        print(f"codriver-car drive: error: {err}")
        return 2
    try:
        policy = load_policy(settings)
        with queued_logging(), contextlib.ExitStack() as stack:
            view = stack.enter_context(rerun_view(args.rerun, name=f"drive {args.vehicle}"))
            loop, platform, recorder = open_car(
                stack, args, settings, clock, policy, advise=advise, record=args.record
            )
            stop = stack.enter_context(stop_on_signals())
            drive(loop, platform, args, recorder, stop, view)
    # One clear line for what a user can fix: a camera, a port, a model file, a scenario.
    except (CodriverError, OSError) as err:
        print(f"codriver-car drive: error: {err}")
        return 2
    return 0


def open_car(
    stack: contextlib.ExitStack,
    args: argparse.Namespace,
    settings: DriveSettings,
    clock: MonotonicClock,
    policy: Policy,
    *,
    advise: bool,
    record: str | None,
    teleop: bool = False,
) -> tuple[ControlLoop, Platform, RouteRecorder | None]:
    """Open the platform, the link and (into `record`) a recorder, each closed by `stack`,
    and wire the control loop to them (`drive` and `record` alike); the recorder is a tick
    hook, so the caller passes it to the loop's `run`."""
    platform = build_platform(args, clock, settings.rate_hz)
    stack.callback(platform.close)
    link = stack.enter_context(open_link(args, advise=advise, jpeg_quality=settings.jpeg_quality))
    recorder = None
    if record is not None:
        recorder = open_recorder(
            record, vehicle=args.vehicle, camera_profile=platform.camera_profile, teleop=teleop
        )
        stack.callback(recorder.close)
    loop = ControlLoop(
        settings,
        vehicle=args.vehicle,
        camera=platform.camera,
        actuator=platform.actuator,
        policy=policy,
        clock=clock,
        link=link,
        odometer=platform.odometer,
        stepped=platform.stepped,
    )
    return loop, platform, recorder


def drive(
    loop: ControlLoop,
    platform: Platform,
    args: argparse.Namespace,
    recorder: RouteRecorder | None,
    stop: threading.Event,
    view: RerunView | None = None,
) -> None:
    """Drive until stopped (a real car) or through the episodes (a simulator, a route each);
    the recorder and the view see every tick."""
    hooks: list[Callable[[TickReport], None]] = [StatusLog(loop)]
    hooks += [log for log in (recorder, view) if log is not None]
    if isinstance(loop.link, ZenohLink) and loop.settings.advise_hz > 0:
        hooks.append(AdvisorWatch(loop.link, dialled(args)))

    def status(report: TickReport) -> None:
        for hook in hooks:
            hook(report)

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
