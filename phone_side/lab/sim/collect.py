"""`codriver-car collect`: record expert routes in the simulator as a training dataset.

Each route drives one scenario on one side (LEFT / RIGHT around the obstacles, MIDDLE when the
scenario has none), with a seeded start jitter and seeded steering-noise pulses added to what is
*executed*; the recorded action is the expert's clean command, so the policy also learns to
recover. Routes are written with phone_side.car.dataset.RouteWriter; a route is complete only when
it reached the goal. Rerunning into the same folder skips complete routes and redoes the rest.
"""

from __future__ import annotations

import argparse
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
    side: Command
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


def plan_routes(scenarios: Sequence[str], routes: int, seed: int) -> list[RoutePlan]:
    """Route i takes the i-th (scenario, side) pair, cycling: S010 gives LEFT and RIGHT routes,
    a scenario without blocking obstacles gives MIDDLE routes."""
    from phone_side.lab.sim.oracle import obstacle_groups
    from phone_side.lab.sim.scenario import load_scenario

    pairs = []
    for name in scenarios:
        scenario = load_scenario(name)
        blocking = any(g.blocking for g in obstacle_groups(scenario))
        sides = (Command.LEFT, Command.RIGHT) if blocking else (Command.MIDDLE,)
        pairs += [(name, scenario.name, side) for side in sides]
    plans = []
    for i in range(routes):
        given, name, side = pairs[i % len(pairs)]
        route_id = f"{i:04d}_{re.sub(r'[^A-Za-z0-9_.-]', '_', name)}_{side.value.lower()}"
        plans.append(RoutePlan(i, route_id, given, side, seed + i))
    return plans


def collect(
    out: Path,
    scenarios: Sequence[str],
    routes: int,
    seed: int = 0,
    control_hz: float = 30.0,
    noise: SteeringNoise = SteeringNoise(),
    width: int = 320,
    height: int = 160,
    progress: bool = True,
) -> CollectSummary:
    """Write `routes` routes into `out`, keeping complete ones already there."""
    from tqdm import tqdm

    from phone_side.car.dataset import DatasetError, load_route
    from phone_side.lab.sim.hallway_sim import HallwaySim

    out.mkdir(parents=True, exist_ok=True)
    summary = CollectSummary()
    t0 = time.monotonic()
    sims: dict[str, HallwaySim] = {}
    try:
        for plan in tqdm(plan_routes(scenarios, routes, seed), desc="routes", disable=not progress):
            route_dir = out / plan.route_id
            if route_dir.exists():
                try:
                    if load_route(route_dir) is not None:
                        summary.skipped += 1
                        continue
                except DatasetError as e:
                    log.warning("redoing %s: %s", plan.route_id, e)
                shutil.rmtree(route_dir)
            if plan.scenario not in sims:
                sims[plan.scenario] = HallwaySim(
                    plan.scenario, width=width, height=height, control_hz=control_hz
                )
            frames = _record_with_retries(sims[plan.scenario], plan, out, noise)
            if frames is None:
                summary.failed.append(plan.route_id)
            else:
                summary.written += 1
                summary.frames += frames
    finally:
        for sim in sims.values():
            sim.close()
    summary.seconds = time.monotonic() - t0
    return summary


class _RouteFailed(Exception):
    """The noisy drive did not reach the goal; the route is discarded."""


def _record_with_retries(sim: Any, plan: RoutePlan, out: Path, noise: SteeringNoise) -> int | None:
    for attempt in range(MAX_ATTEMPTS):
        seed = plan.seed + attempt * _ATTEMPT_SEED_STRIDE
        try:
            return record_route(sim, plan, seed, out, noise)
        except _RouteFailed as e:
            log.info("route %s seed %d failed (%s); retrying", plan.route_id, seed, e)
            shutil.rmtree(out / plan.route_id, ignore_errors=True)
    log.warning("route %s failed %d times; left out", plan.route_id, MAX_ATTEMPTS)
    return None


def record_route(sim: Any, plan: RoutePlan, seed: int, out: Path, noise: SteeringNoise) -> int:
    """Drive one route with the expert and write it; raises _RouteFailed if it does not succeed."""
    from phone_side.car.dataset import RouteWriter
    from phone_side.lab.sim.expert import Expert

    image = sim.reset(seed)
    expert = Expert(sim, plan=plan.side)
    nudge = NoiseProcess(noise, sim.dt_s, seed)
    extra = {
        "scenario": sim.scenario.name,
        "seed": seed,
        "side": plan.side.value,
        "control_hz": sim.control_hz,
        "noise_scale": noise.scale,
    }
    with RouteWriter(
        out, plan.route_id, label=plan.side, source="sim", camera_profile="sim", extra=extra
    ) as writer:
        while True:
            steering, throttle, _ = expert.act()
            writer.add(image, round(sim.t_s * 1e9), steering, throttle)
            executed = min(1.0, max(-1.0, steering + nudge()))
            result = sim.step(executed, throttle)
            if result.done:
                break
            image = result.image
        assert result.outcome is not None
        if not result.outcome.success:
            raise _RouteFailed(f"{result.outcome.kind} {result.outcome.detail}")
        return int(writer.frames)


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
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:

    if args.routes < 1 or not math.isfinite(args.noise) or args.noise < 0:
        print("codriver-car collect: error: --routes must be >= 1 and --noise >= 0")
        return 2
    try:
        summary = collect(
            args.out,
            args.scenario,
            args.routes,
            seed=args.seed,
            control_hz=args.hz,
            noise=SteeringNoise(scale=args.noise),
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
