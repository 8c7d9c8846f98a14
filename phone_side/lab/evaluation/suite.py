"""What to evaluate: one setting from the command line, the paper's matrix, the tuning suite,
or the generalization suite (generated scenes of a held-out split)."""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, replace
from pathlib import Path

from phone_side.car.settings import DriveSettings
from phone_side.lab.evaluation.settings import TrialSettings
from shared import given_settings

PAPER_SCENARIOS = ("S010", "zigzag", "S110", "S011", "moving-car", "moving-ped", "moving-car-ped")
# None: the policy alone; "vision" stands for the advisor under test (eval's --backend)
PAPER_ADVISORS = (None, "vision", "oracle")
LATENCIES_S = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0)
TUNED_LATENCIES_S = (1.0, 2.0, 4.0, 8.0)
ERROR_RATES = (0.1, 0.3, 0.5)  # a wrong answer's chance: how right must a VLM be?
# The generalization suite's scenes: (family, count) of the chosen split, seeds 0..count-1.
GENERALIZATION_SCENES = (
    ("one", 6), ("two", 5), ("mirror", 5), ("three", 6),
    ("narrow", 5), ("wide", 5), ("dim", 4), ("backlight", 4),
)  # fmt: skip
PIPELINE_FRAMES = 20  # the most frames the tuned setting keeps in flight for one car
# The oldest advice the tuned setting drove on at full speed (2 s latency, 20 frames in flight:
# age p90 2.10 s); older advice slows the car in proportion, so it goes no farther per answer.
FULL_SPEED_AGE_S = 2.1


@dataclass(frozen=True)
class Batch:
    """Trials of one setting. `backend` names the advisor backend, None for the policy alone."""

    name: str
    settings: TrialSettings
    seeds: tuple[int, ...]
    backend: str | None


def usable_max_age_s(latency_s: float) -> float:
    """The suites' max age at a latency: an answer must be usable on arrival, so at least its
    latency plus a margin (and never below the car's default, 2 s)."""
    return max(DriveSettings().max_age_s, latency_s + 1.0)


def pipeline_depth(latency_s: float, advise_hz: float) -> int:
    """Frames in flight that cover the latency: one per advise period."""
    return max(1, math.ceil(latency_s * advise_hz - 1e-9))


def tuned(settings: TrialSettings, latency_s: float) -> TrialSettings:
    """The best setting the tuning suite found at 2 s (docs/results.md), for any latency: frames
    in flight over the whole latency (at most PIPELINE_FRAMES, sending fewer frames a second if
    need be); while no fresh instruction is held, half throttle, less beyond 2 s latency so the
    car goes no farther before the first answer than at 2 s; and less throttle the older the
    advice beyond FULL_SPEED_AGE_S."""
    if latency_s <= 0:
        raise ValueError("the tuned setting is for a latency > 0")
    advise_hz = min(settings.driving.advise_hz, PIPELINE_FRAMES / latency_s)
    return replace(settings, latency_s=latency_s).drive(
        max_age_s=usable_max_age_s(latency_s),
        advise_hz=advise_hz,
        inflight=pipeline_depth(latency_s, advise_hz),
        fallback_throttle_scale=min(0.5, 1.0 / latency_s),
        full_speed_age_s=FULL_SPEED_AGE_S,
    )


def _base(args: argparse.Namespace, scenario: str) -> TrialSettings:
    """The trial and driving settings the command line gave, for `scenario`."""
    return TrialSettings(
        scenario, **given_settings(TrialSettings, args),
        driving=DriveSettings(**given_settings(DriveSettings, args)),
    )  # fmt: skip


def _batch(
    name: str, settings: TrialSettings, backend: str | None, args: argparse.Namespace
) -> Batch:
    advised = backend is not None
    settings = replace(
        settings,
        advisor="server" if advised else "none",
        key_prefix=f"eval/{backend}" if advised and args.connect is None else settings.key_prefix,
    )
    return Batch(name, settings, tuple(range(args.seed, args.seed + args.trials)), backend)


def single_batch(args: argparse.Namespace) -> Batch:
    if args.advisor == "fixed":
        if args.command is None:
            raise ValueError("--advisor fixed needs --command LEFT|MIDDLE|RIGHT")
        settings = replace(_base(args, args.scenario), advisor="fixed", fixed_command=args.command)
        seeds = tuple(range(args.seed, args.seed + args.trials))
        return Batch(f"{args.scenario} fixed {args.command}", settings, seeds, None)
    backend = args.backend if args.advisor == "server" else None
    batch = _batch(
        f"{args.scenario} {backend or 'none'}", _base(args, args.scenario), backend, args
    )
    changes = batch.settings.flags_changed()
    return replace(batch, name=f"{batch.name}, {changes}") if changes else batch


def paper_suite(args: argparse.Namespace) -> list[Batch]:
    """The paper's Table 1 / appendix matrix, then the latency sweep on zigzag: naive (one
    frame in flight, no slow-down) for both advisors, and the tuned setting for the oracle;
    then the oracle made wrong at random, to model a VLM's mistakes. `--backend` names the
    advisor under test (vision unless given: a VLM behind openai, or transformers), beside
    the policy alone and the oracle."""
    under_test = args.backend if args.backend != "oracle" else "vision"
    advisors = [under_test if advisor == "vision" else advisor for advisor in PAPER_ADVISORS]
    batches = [
        _batch(f"{scenario} {backend or 'none'}", _base(args, scenario), backend, args)
        for scenario in PAPER_SCENARIOS
        for backend in advisors
    ]
    for backend in ("oracle", under_test):
        for latency_s in LATENCIES_S:
            settings = replace(_base(args, "zigzag"), latency_s=latency_s).drive(
                max_age_s=usable_max_age_s(latency_s)
            )
            batches.append(
                _batch(f"zigzag {backend} latency {latency_s:g}s", settings, backend, args)
            )
    for latency_s in TUNED_LATENCIES_S:
        settings = tuned(_base(args, "zigzag"), latency_s)
        batches.append(
            _batch(f"zigzag oracle tuned latency {latency_s:g}s", settings, "oracle", args)
        )
    for error_rate in ERROR_RATES:
        settings = replace(_base(args, "zigzag"), error_rate=error_rate)
        batches.append(_batch(f"zigzag oracle errors {error_rate:g}", settings, "oracle", args))
    return batches


def tuning_suite(args: argparse.Namespace) -> list[Batch]:
    """At a latency where the naive setting fails (--latency, 2 s if not given), what the
    design allows: frames in flight (up to a full pipeline, latency x frame rate), a slow-down
    while no fresh instruction is held, a speed cap, and the instruction max age."""
    base = _base(args, "zigzag")
    latency_s = base.latency_s or 2.0
    naive = replace(base, latency_s=latency_s).drive(
        inflight=1,
        fallback_throttle_scale=1.0,
        max_throttle=1.0,
        max_age_s=usable_max_age_s(latency_s),
    )
    pipeline = pipeline_depth(latency_s, naive.driving.advise_hz)
    variants = {"naive": naive}
    for inflight in sorted({4, 8, pipeline}):
        variants[f"inflight {inflight}"] = naive.drive(inflight=inflight)
    for scale in (0.5, 0.25, 0.0):
        variants[f"slow-down {scale:g}"] = naive.drive(fallback_throttle_scale=scale)
    for cap in (0.75, 0.5):
        variants[f"speed cap {cap:g}"] = naive.drive(max_throttle=cap)
    for max_age_s in (latency_s + 0.5, latency_s + 3.0):
        variants[f"max age {max_age_s:g}s"] = naive.drive(max_age_s=max_age_s)
    variants[f"inflight {pipeline} + speed cap 0.75"] = naive.drive(
        inflight=pipeline, max_throttle=0.75
    )
    variants[f"inflight {pipeline} + slow-down 0.5"] = naive.drive(
        inflight=pipeline, fallback_throttle_scale=0.5
    )
    backend = args.backend
    return [
        _batch(f"zigzag {backend} latency {latency_s:g}s {label}", settings, backend, args)
        for label, settings in variants.items()
    ]


def generalization_suite(args: argparse.Namespace) -> list[Batch]:
    """One trial per generated scene of the split (`--split`, test unless given) for the
    policy alone, the advisor under test and the oracle. The scenes are written to OUT/scenes
    (the same files every time: the generator is seeded), so a failed trial can be replayed."""
    from phone_side.lab.sim.generate import write_scenes

    if args.out is None:
        raise ValueError("--suite generalization needs --out DIR (its scenes are written there)")
    under_test = args.backend if args.backend != "oracle" else "vision"
    paths: list[Path] = []
    for family, count in GENERALIZATION_SCENES:
        paths += write_scenes(args.out / "scenes", family, args.split, range(count))
    seeds = (args.seed,)
    return [
        replace(_batch(f"{path.stem} {backend or 'none'}", _base(args, str(path)), backend, args),
                seeds=seeds)
        for path in paths
        for backend in (None, under_test, "oracle")
    ]  # fmt: skip


SUITES = {"paper": paper_suite, "tuning": tuning_suite, "generalization": generalization_suite}
