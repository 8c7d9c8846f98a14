"""`codriver-car collect`: record expert routes in the simulator as a training dataset.

Each route drives one scenario on one side (LEFT / RIGHT around the obstacles, MIDDLE when the
scenario has none), with a seeded start jitter and seeded steering-noise pulses added to what is
*executed*; the recorded action is the expert's clean command, so the policy also learns to
recover. Routes are written with phone_side.car.dataset.RouteWriter; a route is complete only when
it reached the goal. Rerunning into the same folder skips complete routes and redoes the rest.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import re
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shared import Command

log = logging.getLogger(__name__)

MAX_ATTEMPTS = 3  # a route whose noisy drive fails is redone with another seed
_ATTEMPT_SEED_STRIDE = 100_003


@dataclass(frozen=True)
class RoutePlan:
    index: int
    route_id: str
    scenario: str  # name or path, as given
    side: Command | None  # None: a course, each group on the oracle's side
    seed: int


@dataclass(frozen=True)
class SteeringNoise:
    """Pulses of constant steering offset, as a human nudging the car (OpenBot-style noise).

    rate_per_s: expected pulse starts per second; each lasts duration_s and has a magnitude
    drawn from magnitude (times `scale`), with a random sign.
    """

    scale: float = 1.0
    rate_per_s: float = 0.5
    magnitude: tuple[float, float] = (0.15, 0.4)
    duration_s: tuple[float, float] = (0.15, 0.45)


class NoiseProcess:
    """Seeded realisation of SteeringNoise, one value per control step."""

    def __init__(self, spec: SteeringNoise, dt_s: float, seed: int) -> None:
        self.spec, self.dt_s = spec, dt_s
        self.rng = np.random.default_rng(seed)
        self._value, self._left_s = 0.0, 0.0

    def __call__(self) -> float:
        if self._left_s <= 0.0:
            self._value = 0.0
            if self.spec.scale > 0 and self.rng.random() < self.spec.rate_per_s * self.dt_s:
                sign = 1.0 if self.rng.random() < 0.5 else -1.0
                self._value = sign * self.spec.scale * self.rng.uniform(*self.spec.magnitude)
                self._left_s = self.rng.uniform(*self.spec.duration_s)
        self._left_s -= self.dt_s
        return self._value


@dataclass
class CollectSummary:
    written: int = 0
    skipped: int = 0  # already complete in the folder
    failed: list[str] = field(default_factory=list)  # route ids that failed MAX_ATTEMPTS times
    frames: int = 0
    seconds: float = 0.0


def plan_routes(
    scenarios: Sequence[str], routes: int, seed: int, prefix: str = "", courses: bool = False
) -> list[RoutePlan]:
    """Route i takes the i-th (scenario, side) pair, cycling: S010 gives LEFT and RIGHT routes,
    a scenario without blocking obstacles gives MIDDLE routes; with `courses` every scenario
    is one course route, each group passed on the oracle's side. prefix starts every route id."""
    from phone_side.lab.sim.oracle import obstacle_groups
    from phone_side.lab.sim.scenario import load_scenario

    pairs = []
    for name in scenarios:
        scenario = load_scenario(name)
        blocking = any(g.blocking for g in obstacle_groups(scenario))
        sides: tuple[Command | None, ...] = (
            (None,) if courses else (Command.LEFT, Command.RIGHT) if blocking else (Command.MIDDLE,)
        )
        pairs += [(name, scenario.name, side) for side in sides]
    plans = []
    for i in range(routes):
        given, name, side = pairs[i % len(pairs)]
        kind = "course" if side is None else side.value.lower()
        route_id = f"{prefix}{i:04d}_{re.sub(r'[^A-Za-z0-9_.-]', '_', name)}_{kind}"
        plans.append(RoutePlan(i, route_id, given, side, seed + i))
    return plans


def collect(
    out: Path,
    scenarios: Sequence[str],
    routes: int,
    seed: int = 0,
    control_hz: float = 30.0,
    noise: SteeringNoise = SteeringNoise(),
    camera: str = "sim",
    workers: int = 1,
    progress: bool = True,
    width: int | None = None,
    height: int | None = None,
    policy: str | None = None,
    prefix: str = "",
    courses: bool = False,
) -> CollectSummary:
    """Write `routes` routes into `out`, keeping complete ones already there.

    camera: the simulator's rig ("sim", or "iphone" for the phone's full frame; the routes name
    the car-side camera profile of the same name). workers > 1 drives the routes in that many
    spawned processes. width / height: another size for the `sim` rig (tests draw tiny frames).
    policy: a model file that drives instead of the noisy expert, told each route's side as its
    instruction; the expert still labels every frame (DAgger: the policy's own mistakes become
    data), and a route that fails is kept up to its end. prefix: starts every route id.
    courses: every scenario is one route, each group passed on the oracle's side (what the
    policy meets when advised on a course: one side, then the other for the next group).
    """
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    plans = plan_routes(scenarios, routes, seed, prefix, courses)
    job = _Job(out, control_hz, noise, camera, progress and workers == 1, width, height, policy)
    if workers <= 1:
        summary = job(plans)
    else:
        import multiprocessing

        parts = [plans[i::workers] for i in range(workers)]
        with multiprocessing.get_context("spawn").Pool(workers) as pool:
            summary = CollectSummary()
            for part in pool.imap_unordered(job, parts):
                summary.written += part.written
                summary.skipped += part.skipped
                summary.failed += part.failed
                summary.frames += part.frames
    summary.seconds = time.monotonic() - t0
    return summary


@dataclass(frozen=True)
class _Job:
    """Drives a list of route plans in one process (picklable, for spawned workers)."""

    out: Path
    control_hz: float
    noise: SteeringNoise
    camera: str
    progress: bool
    width: int | None
    height: int | None
    policy: str | None

    def __call__(self, plans: list[RoutePlan]) -> CollectSummary:
        from tqdm import tqdm

        from phone_side.car.dataset import DatasetError, load_route
        from phone_side.lab.sim.hallway_sim import HallwaySim

        summary = CollectSummary()
        sim: HallwaySim | None = None  # one open world at a time: generated scenes are many
        opened = ""  # the scenario `sim` drives
        driver = None if self.policy is None else _PolicyDriver(self.policy)
        try:
            for plan in tqdm(plans, desc="routes", disable=not self.progress):
                folders = route_folders(self.out, plan)
                if folders:
                    try:
                        if all(load_route(folder) is not None for folder in folders):
                            summary.skipped += 1
                            continue
                    except DatasetError as e:
                        log.warning("redoing %s: %s", plan.route_id, e)
                    for folder in folders:
                        shutil.rmtree(folder)
                if sim is None or opened != plan.scenario:
                    if sim is not None:
                        sim.close()
                    opened = plan.scenario
                    sim = HallwaySim(
                        plan.scenario,
                        width=self.width,
                        height=self.height,
                        control_hz=self.control_hz,
                        camera=self.camera,
                    )
                if driver is None:
                    frames = _record_with_retries(sim, plan, self.out, self.noise)
                else:
                    frames = record_route(sim, plan, plan.seed, self.out, self.noise, driver)
                if frames is None:
                    summary.failed.append(plan.route_id)
                else:
                    summary.written += 1
                    summary.frames += frames
        finally:
            if sim is not None:
                sim.close()
        return summary


class _PolicyDriver:
    """A policy file driving with the route's side as its instruction (loaded once per process)."""

    def __init__(self, path: str) -> None:
        from phone_side.car.policy.load import load_policy

        self.policy = load_policy(path, threads=1)

    def __call__(self, image_rgb: np.ndarray, side: Command) -> tuple[float, float]:
        out = self.policy.act(image_rgb, side)
        return out.steering, out.throttle


def route_folders(out: Path, plan: RoutePlan) -> list[Path]:
    """The folders a plan's route is written to, as far as they exist: a course has one per
    run of equal label."""
    if plan.side is not None:
        return [out / plan.route_id] if (out / plan.route_id).exists() else []
    return sorted(out.glob(f"{plan.route_id}.*"))


class _RouteFailed(Exception):
    """The noisy drive did not reach the goal; the route is discarded."""


def _record_with_retries(sim: Any, plan: RoutePlan, out: Path, noise: SteeringNoise) -> int | None:
    for attempt in range(MAX_ATTEMPTS):
        seed = plan.seed + attempt * _ATTEMPT_SEED_STRIDE
        try:
            return record_route(sim, plan, seed, out, noise)
        except _RouteFailed as e:
            log.info("route %s seed %d failed (%s); retrying", plan.route_id, seed, e)
            for folder in route_folders(out, plan):
                shutil.rmtree(folder, ignore_errors=True)
    log.warning("route %s failed %d times; left out", plan.route_id, MAX_ATTEMPTS)
    return None


def record_route(
    sim: Any,
    plan: RoutePlan,
    seed: int,
    out: Path,
    noise: SteeringNoise,
    driver: _PolicyDriver | None = None,
) -> int:
    """Drive one route and write the expert's labels. Without a driver the noisy expert drives
    and a drive that fails raises _RouteFailed; with one, the driver drives (told the route's
    side, or on a course the oracle's side for the next group) and the route is kept however
    it ends. A course is written as one route per run of equal label (`ID.00`, `ID.01`, ...):
    a route has one label."""
    from phone_side.car.dataset import RouteWriter
    from phone_side.lab.sim.expert import Expert

    image = sim.reset(seed)
    expert = Expert(sim, plan="oracle" if plan.side is None else plan.side)
    nudge = NoiseProcess(noise, sim.dt_s, seed)
    extra = {
        "scenario": sim.scenario.name,
        "seed": seed,
        "side": "course" if plan.side is None else plan.side.value,
        "control_hz": sim.control_hz,
        "noise_scale": noise.scale,
        "driver": "expert" if driver is None else "policy",
    }
    with contextlib.ExitStack() as stack:
        writer: RouteWriter | None = None
        frames = segments = 0
        while True:
            steering, throttle, label = expert.act()
            if writer is None or writer.label is not label:
                if writer is not None:
                    frames += writer.frames
                    stack.close()  # the finished run of one label is a complete route
                route_id = (
                    plan.route_id if plan.side is not None else f"{plan.route_id}.{segments:02d}"
                )
                segments += 1
                writer = stack.enter_context(RouteWriter(
                    out, route_id, label=label, source="sim", camera_profile=sim.camera_rig,
                    extra=extra,
                ))  # fmt: skip
            writer.add(
                image, round(sim.t_s * 1e9), steering, throttle, sim.geometry(), sim.layout()
            )
            if driver is None:
                result = sim.step(min(1.0, max(-1.0, steering + nudge())), throttle)
            else:
                result = sim.step(*driver(image, label))
            if result.done:
                break
            image = result.image
        assert result.outcome is not None
        if driver is None and not result.outcome.success:
            raise _RouteFailed(f"{result.outcome.kind} {result.outcome.detail}")
        return frames + writer.frames


# ---- command line ---------------------------------------------------------------------------


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "collect",
        help="record expert routes in the simulator as a training dataset",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--scenario",
        action="append",
        required=True,
        metavar="NAME_OR_PATH",
        help="scenario to drive; repeat to mix (e.g. --scenario S010 --scenario "
        "empty gives LEFT, RIGHT and MIDDLE routes in turn)",
    )
    parser.add_argument("--routes", type=int, default=60, help="number of routes (default 60)")
    parser.add_argument("--out", type=Path, required=True, help="dataset folder")
    parser.add_argument("--seed", type=int, default=0, help="route i uses seed SEED + i")
    parser.add_argument("--hz", type=float, default=30.0, help="control and recording rate")
    parser.add_argument(
        "--noise", type=float, default=1.0, help="scale of the executed steering noise (0 = none)"
    )
    parser.add_argument(
        "--camera",
        choices=("sim", "iphone"),
        default="sim",
        help="the simulator's camera rig: sim (320x160, the policy's input) or iphone (the "
        "paper's 640x480 phone frame, cropped by the car's iphone profile)",
    )
    parser.add_argument("--workers", type=int, default=1, help="processes driving routes")
    parser.add_argument(
        "--policy",
        metavar="MODEL",
        help="let this policy drive (told each route's side) while the expert labels the "
        "frames: a DAgger round (docs/policy.md)",
    )
    parser.add_argument("--prefix", default="", help="start every route id with this")
    parser.add_argument(
        "--courses",
        action="store_true",
        help="drive each scenario as one course, every group on the oracle's side (written as "
        "one route per run of equal label)",
    )
    parser.add_argument(
        "--wait-latency",
        type=float,
        metavar="S",
        help="with --policy: drive each scenario once as a course through the car's own control "
        "loop, advised by the oracle S seconds late, and write only the frames the car waited "
        "on (wait routes, docs/dataset.md; the camera is the policy's)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:

    if args.routes < 1 or not math.isfinite(args.noise) or args.noise < 0:
        print("codriver-car collect: error: --routes must be >= 1 and --noise >= 0")
        return 2
    if args.wait_latency is not None and (args.policy is None or not args.wait_latency > 0):
        print("codriver-car collect: error: --wait-latency needs --policy and a latency > 0 s")
        return 2
    try:
        if args.wait_latency is not None:
            from phone_side.lab.training.waits import collect_waits

            waits = collect_waits(
                args.out, args.scenario, args.policy, args.wait_latency, args.hz,
                seed=args.seed, workers=max(1, args.workers),
            )  # fmt: skip
            print(
                f"{waits.written} wait routes written ({waits.frames} frames), {waits.skipped} "
                f"courses driven before, in {waits.seconds:.1f} s -> {args.out}"
            )
            return 0
        summary = collect(
            args.out,
            args.scenario,
            args.routes,
            seed=args.seed,
            control_hz=args.hz,
            noise=SteeringNoise(scale=args.noise),
            camera=args.camera,
            workers=max(1, args.workers),
            policy=args.policy,
            prefix=args.prefix,
            courses=args.courses,
            progress=not args.no_progress,
        )
    except KeyboardInterrupt:
        log.warning("interrupted: complete routes are kept; rerun the same command to continue")
        return 130
    failed = summary.failed
    print(
        f"{summary.written} routes written ({summary.frames} frames), {summary.skipped} already "
        f"complete, {len(failed)} failed, in {summary.seconds:.1f} s -> {args.out}"
    )
    return 1 if failed else 0
