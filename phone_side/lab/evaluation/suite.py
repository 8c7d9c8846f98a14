"""What to evaluate: one setting from the command line, the paper's matrix, the tuning suite,
or the generalization suite (generated scenes of a held-out split)."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
from pathlib import Path

from phone_side.car.settings import DriveSettings
from phone_side.lab.evaluation.server_process import eval_prefix
from phone_side.lab.evaluation.settings import TrialSettings
from shared import given_settings

PAPER_SCENARIOS = ("S010", "zigzag", "S110", "S011", "moving-car", "moving-ped", "moving-car-ped")
# None: the policy alone; "vision" stands for the advisor under test (eval's --backend)
PAPER_ADVISORS = (None, "vision", "oracle")
LATENCIES_S = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0)
ERROR_RATES = (0.1, 0.3, 0.5)  # a wrong answer's chance: how right must a VLM be?
# The generalization suite's scenes: (family, count) of the chosen split, seeds 0..count-1.
GENERALIZATION_SCENES = (
    ("one", 6), ("two", 5), ("mirror", 5), ("three", 6),
    ("narrow", 5), ("wide", 5), ("dim", 4), ("backlight", 4),
)  # fmt: skip
# The tuning suite: the car's slow-advice settings are chosen on the validation scenes and
# seeds, and reported on the test ones (zigzag, seeds from --seed); scenes and seeds disjoint.
VAL_SCENARIOS = ("S011", "S110")
VAL_SEED0 = 100
# (wait throttle scale, wait reach m): the candidates for the car's defaults (the wait reach
# was chosen again on the generalization suite's validation split: docs/results.md)
WAIT_CANDIDATES = ((0.25, 2.0), (0.25, 1.0), (0.5, 1.0))
# What an advisor's MIDDLE does while a decision is ahead, tried with misreadings in runs.
MIDDLE_AHEAD_CANDIDATES = ("keep-side", "follow")
# Whether the car drives on the next decision an answer names, and how far the answers must
# agree on it: (--next-decision, --next-agreement), tried on a two-group course, since a
# one-group scene has no next decision to misread.
NEXT_DECISION_VAL_SCENARIO = "zagzig"
NEXT_DECISION_CANDIDATES = (("wait", 0.0), ("use", 0.0), ("use", 0.5), ("use", 0.67))
# Which answer's command the car drives on (--first-command), tried on the two-group course
# with misreadings in runs, instant and late.
FIRST_COMMAND_CANDIDATES = ("vote", "newest")
TEST_LATENCIES_S = (0.0, 2.0, 4.0, 8.0)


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


def _base(args: argparse.Namespace, scenario: str) -> TrialSettings:
    """The trial and driving settings the command line gave, for `scenario`."""
    return TrialSettings(
        scenario, **given_settings(TrialSettings, args),
        driving=DriveSettings(**given_settings(DriveSettings, args)),
    )  # fmt: skip


def _batch(
    name: str, settings: TrialSettings, backend: str | None, args: argparse.Namespace
) -> Batch:
    own = backend is not None and args.connect is None  # an advisor eval starts for itself
    settings = replace(
        settings,
        advisor="none" if backend is None else "server",
        key_prefix=eval_prefix(backend) if own and backend else settings.key_prefix,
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
    """The paper's Table 1 / appendix matrix, then the latency sweep on zigzag with the car's
    defaults for both advisors; then the oracle made wrong at random, to model a VLM's
    mistakes. `--backend` names the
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
    for error_rate in ERROR_RATES:
        settings = replace(_base(args, "zigzag"), error_rate=error_rate)
        batches.append(_batch(f"zigzag oracle errors {error_rate:g}", settings, "oracle", args))
    return batches


def tuning_suite(args: argparse.Namespace) -> list[Batch]:
    """The car's settings for slow advice, chosen on one split and reported on the other.

    `--split val`: each candidate wait scale and wait reach on S011 and S110 at 8 s latency
    (--latency, if given), and each `--middle-ahead` with a fifth of the answers wrong in runs
    of 1 s at no latency, and each next-decision candidate on zagzig at 8 s, with and without
    those misreadings, and each `--first-command` on zagzig with them at 0 and 8 s (at 8 s the
    default's row is the next-decision default's), seeds from 100. `--split test`: the car's
    defaults on zigzag at 0, 2, 4 and 8 s, at a lognormal latency (p50 4 s, p90 8 s), and with
    a fifth of the answers wrong in runs of 1 s (at 0 and 8 s), seeds from --seed."""
    backend = args.backend
    if args.split == "val":
        latency_s = _base(args, "S011").latency_s or 8.0
        seeds = tuple(range(VAL_SEED0 + args.seed, VAL_SEED0 + args.seed + args.trials))
        return [
            replace(_batch(
                f"{scenario} {backend} latency {latency_s:g}s wait {scale:g} creep {reach_m:g}m",
                replace(_base(args, scenario), latency_s=latency_s).drive(
                    wait_throttle_scale=scale, wait_reach_m=reach_m,
                    max_age_s=usable_max_age_s(latency_s),
                ),
                backend, args,
            ), seeds=seeds)
            for scale, reach_m in WAIT_CANDIDATES
            for scenario in VAL_SCENARIOS
        ] + [
            replace(_batch(
                f"{scenario} {backend} errors 0.2 in 1s runs middle-ahead {middle}",
                replace(_base(args, scenario), latency_s=0.0, error_rate=0.2, error_run_s=1.0)
                .drive(middle_ahead=middle),
                backend, args,
            ), seeds=seeds)
            for middle in MIDDLE_AHEAD_CANDIDATES
            for scenario in VAL_SCENARIOS
        ] + [
            replace(_batch(
                f"{NEXT_DECISION_VAL_SCENARIO} {backend} latency {latency_s:g}s{errors}"
                f" next-decision {next_decision} agreement {agreement:g}",
                replace(_base(args, NEXT_DECISION_VAL_SCENARIO), latency_s=latency_s,
                        error_rate=error_rate, error_run_s=1.0 if error_rate else 0.0)
                .drive(next_decision=next_decision, next_agreement=agreement,
                       max_age_s=usable_max_age_s(latency_s)),
                backend, args,
            ), seeds=seeds)
            for error_rate, errors in ((0.2, " errors 0.2 in 1s runs"), (0.0, ""))
            for next_decision, agreement in NEXT_DECISION_CANDIDATES
        ] + [
            replace(_batch(
                f"{NEXT_DECISION_VAL_SCENARIO} {backend} latency {latency:g}s errors 0.2 in 1s"
                f" runs first-command {first}",
                replace(_base(args, NEXT_DECISION_VAL_SCENARIO), latency_s=latency,
                        error_rate=0.2, error_run_s=1.0)
                .drive(first_command=first, max_age_s=usable_max_age_s(latency)),
                backend, args,
            ), seeds=seeds)
            for latency in (0.0, latency_s)
            for first in FIRST_COMMAND_CANDIDATES
            # the default at the latency is the next-decision rows' default row: not run twice
            if latency == 0.0 or first != DriveSettings().first_command
        ]  # fmt: skip
    base = _base(args, "zigzag")
    variants = {
        f"latency {latency_s:g}s": replace(base, latency_s=latency_s).drive(
            max_age_s=usable_max_age_s(latency_s)
        )
        for latency_s in TEST_LATENCIES_S
    }
    variants["latency 4s p90 8s"] = replace(base, latency_s=4.0, latency_p90_s=8.0)
    for latency_s in (0.0, 8.0):
        variants[f"latency {latency_s:g}s errors 0.2 in 1s runs"] = replace(
            variants[f"latency {latency_s:g}s"], error_rate=0.2, error_run_s=1.0
        )
    return [
        _batch(f"zigzag {backend} {label}", settings, backend, args)
        for label, settings in variants.items()
    ]


def generalization_suite(args: argparse.Namespace) -> list[Batch]:
    """One trial per generated scene of the split (`--split`, test unless given) for the
    policy alone, the advisor under test and the oracle. The scenes are written to OUT/scenes
    (the same files every time: the generator is seeded), so a failed trial can be replayed.
    `--scene-set K` takes each family's K-th run of seeds (set 0: seeds 0..count-1), so sets
    never share a scene. `--advisors` drives only the rows it names (`oracle`, say)."""
    from phone_side.lab.sim.generate import write_scenes

    if args.out is None:
        raise ValueError("--suite generalization needs --out DIR (its scenes are written there)")
    under_test = args.backend if args.backend != "oracle" else "vision"
    advisors = args.advisors or (None, under_test, "oracle")
    paths: list[Path] = []
    first = args.scene_set
    for family, count in GENERALIZATION_SCENES:
        scene_seeds = range(first * count, (first + 1) * count)
        paths += write_scenes(args.out / "scenes", family, args.split, scene_seeds)
    seeds = (args.seed,)
    return [
        replace(_batch(f"{path.stem} {backend or 'none'}", _base(args, str(path)), backend, args),
                seeds=seeds)
        for path in paths
        for backend in advisors
    ]  # fmt: skip


SUITES = {"paper": paper_suite, "tuning": tuning_suite, "generalization": generalization_suite}
