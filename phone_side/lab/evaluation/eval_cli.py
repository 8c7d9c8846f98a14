"""`codriver-car eval`: seeded closed-loop trials in simulation time through a real advisor.

codriver-car eval --scenario zigzag --trials 30 --advisor server --backend oracle
codriver-car eval --suite paper --out runs/paper
codriver-car eval --scenario zigzag --trials 3 --rerun runs/rerun   # one .rrd per trial
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from phone_side.car.rerun_view import SPAWN, add_rerun_arg, is_url, require_rerun, spawn_viewer
from phone_side.car.settings import DriveSettings
from phone_side.lab.evaluation.settings import TrialSettings
from shared import CodriverError, SessionConfig, add_setting_args

if TYPE_CHECKING:
    from phone_side.lab.evaluation.stats import TrialResult
    from phone_side.lab.evaluation.suite import Batch

BACKENDS = ("vision", "oracle", "openai", "transformers")
# codriver-server's own flags for a VLM backend, passed through to the server started for you.
SERVER_FLAGS = (
    ("--base-url", "URL", "openai: the model server's API root"),
    ("--model", "NAME", "openai: the model name it serves"),
    ("--api-key-env", "VAR", "openai: environment variable with the key"),
    ("--constrain", "KIND", "openai: none, json_schema or choice"),
    ("--model-dir", "DIR", "transformers: the model directory"),
    ("--prompt", "naive|cot|FILE", "the prompt"),
    ("--max-tokens", "N", "answer length limit"),
    ("--max-inflight", "K", "requests per vehicle at once (the server's; its default: 1)"),
    ("--max-concurrency", "N", "requests at once over all vehicles (the server's; 8)"),
    ("--answer-delay", "S", "load tests: each answer takes this much longer (--latency-source "
     "paced)"),
)  # fmt: skip


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "eval",
        help="closed-loop evaluation in simulation (success rates with 95 %% intervals)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--scenario", help="built-in scenario name or a scenario JSON file")
    what.add_argument(
        "--suite", choices=("paper", "tuning", "generalization"), help="a predefined matrix"
    )
    parser.add_argument(
        "--split",
        choices=("val", "test"),
        default="test",
        help="generalization and tuning suites: the split to run (choose settings on val, "
        "report test)",
    )
    parser.add_argument(
        "--scene-set",
        type=_set_number,
        default=0,
        metavar="K",
        help="generalization suite: the split's K-th set of scenes (0, the fixed set; 1, 2, ...: "
        "as many other scenes of the same families, for when a split's set 0 is saturated)",
    )
    parser.add_argument(
        "--advisors",
        type=_advisor_list,
        metavar="LIST",
        help="generalization suite: whose rows to drive, comma-separated: none (the policy "
        "alone) and backends, e.g. oracle (default: none, --backend's advisor, oracle)",
    )
    parser.add_argument("--trials", type=int, default=30, help="trials per setting (30)")
    parser.add_argument(
        "--advisor",
        choices=("none", "server", "fixed"),
        default="server",
        help="none: the policy alone; server: a codriver-server; fixed: --command for every frame",
    )
    parser.add_argument(
        "--command", choices=("LEFT", "MIDDLE", "RIGHT"), help="the fixed advisor's instruction"
    )
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="vision",
        help="advisor backend of the server started for you (vision); with --suite paper "
        "the advisor under test beside the policy alone and the oracle",
    )
    server = parser.add_argument_group(
        "the advisor's model (codriver-server's flags; default: the server's)"
    )
    for flag, metavar, text in SERVER_FLAGS:
        server.add_argument(flag, metavar=metavar, help=text)
    parser.add_argument(
        "--connect", metavar="ENDPOINT", help="use this running codriver-server, not a new one"
    )
    add_setting_args(parser.add_argument_group("advisor model"), TrialSettings)
    # No telemetry is evaluated, and ticks run in simulation time: no deadline to miss.
    add_setting_args(
        parser.add_argument_group("car"), DriveSettings,
        exclude=("telemetry_hz", "max_missed_deadlines"),
    )  # fmt: skip
    parser.add_argument("--seed", type=int, default=0, help="first trial's seed (0)")
    parser.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="parallel worker processes (one per CPU core)",
    )
    parser.add_argument("--json", type=Path, metavar="OUT", help="write the results as JSON")
    parser.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="suite: write results.json, results.md and a plot here (paper: latency.png, "
        "tuning: settings.png), and each trial to trials.jsonl as it ends: the same command "
        "again runs only the trials missing",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_rerun_arg(parser, per_trial=True)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from phone_side.lab.evaluation.report import print_summaries, write_suite_outputs
    from phone_side.lab.evaluation.suite import SUITES, single_batch

    if args.trials < 1 or args.workers < 1:
        print("codriver-car eval: error: --trials and --workers must be >= 1")
        return 2
    if args.advisors is not None and args.suite != "generalization":
        print("codriver-car eval: error: --advisors is for --suite generalization")
        return 2
    try:
        if args.rerun is not None:
            require_rerun()  # one line, before a server or a worker starts
        if args.suite is None:
            batches = [single_batch(args)]
            _warn_if_stale_on_arrival(batches[0].settings)
        else:
            batches = SUITES[args.suite](args)
        _check_inputs(batches)
        started = time.monotonic()
        results = _run(batches, args)
        elapsed_s = time.monotonic() - started
    except (CodriverError, ValueError, TimeoutError, RuntimeError) as err:
        print(f"codriver-car eval: error: {err}")
        return 2
    summaries = print_summaries(batches, results)
    trials = sum(len(batch_results) for batch_results in results)
    print(f"{trials} trials in {elapsed_s:.0f} s with {args.workers} workers")
    payload: dict[str, Any] = {
        "command": "codriver-car " + " ".join(sys.argv[1:]),
        "elapsed_s": round(elapsed_s, 1),
        "workers": args.workers,
        "batches": [
            {
                "name": batch.name,
                "backend": batch.backend,
                "settings": batch.settings.to_json(),
                **summary.to_json(),
            }
            for batch, summary in zip(batches, summaries, strict=True)
        ],
    }
    if args.json is not None:
        args.json.write_text(json.dumps(payload, indent=2))
    if args.out is not None:
        write_suite_outputs(args.out, batches, summaries, payload)
    return 0


def _check_inputs(batches: list[Batch]) -> None:
    """Load every scenario and policy here, before an advisor or a worker starts: a typo is
    then one line, not a worker's traceback after the servers came up."""
    from phone_side.car.policy.load import load_policy
    from phone_side.lab.sim.scenario import load_scenario

    for scenario in sorted({batch.settings.scenario for batch in batches}):
        load_scenario(scenario)
    for policy, mirror in {(b.settings.driving.policy, b.settings.driving.mirror) for b in batches}:
        load_policy(policy, mirror=mirror)


def _warn_if_stale_on_arrival(settings: TrialSettings) -> None:
    if settings.advisor == "server" and settings.latency_s >= settings.driving.max_age_s:
        print(
            f"note: every answer arrives older than --max-age {settings.driving.max_age_s:g} s "
            f"(latency {settings.latency_s:g} s), so none is used; pass a larger --max-age"
        )


def _run(batches: list[Batch], args: argparse.Namespace) -> list[list[TrialResult]]:
    """Start one advisor per backend (each under its own key prefix) unless --connect names
    one, then run every batch over the worker processes."""
    from tqdm import tqdm

    from phone_side.lab.evaluation.journal import Journal
    from phone_side.lab.evaluation.runner import run_batches
    from phone_side.lab.evaluation.server_process import (
        ServerProcess,
        eval_advisor_args,
        free_local_endpoint,
    )

    backends = sorted({b.backend for b in batches if b.backend is not None})
    with contextlib.ExitStack() as stack:
        endpoints = [args.connect] if args.connect else []
        if not args.connect:
            for backend in backends:
                endpoint = free_local_endpoint()
                server_args = eval_advisor_args(backend, endpoint, server_flags(args))
                stack.enter_context(ServerProcess(server_args))
                endpoints.append(endpoint)
        session = (
            SessionConfig(mode="peer", listen=("tcp/127.0.0.1:0",), connect=tuple(endpoints))
            if endpoints
            else None
        )
        journal = Journal(args.out / "trials.jsonl") if args.out is not None else None
        results = [_by_seed(journal.done(b).values()) if journal else [] for b in batches]
        pending = []  # (index in batches, batch, seeds still to run)
        for index, batch in enumerate(batches):
            seen = {result.seed for result in results[index]}
            seeds = tuple(seed for seed in batch.seeds if seed not in seen)
            if seeds:
                pending.append((index, batch, seeds))
        if journal is not None and any(results):
            print(f"resuming: {sum(map(len, results))} trials already in {journal.path}")
        total = sum(len(seeds) for _, _, seeds in pending)

        def record(position: int, result: TrialResult) -> None:
            progress.update()
            if journal is not None:
                journal.append(pending[position][1], result)

        rerun = _rerun_target(args.rerun, total)
        with tqdm(total=total, unit="trial", disable=args.no_progress) as progress:
            fresh = run_batches(
                [(batch.settings, seeds) for _, batch, seeds in pending],
                session=session,
                workers=max(1, min(args.workers, total)),
                on_result=record,
                names=[batch.name for _, batch, _ in pending],
                rerun=rerun,
            )
        for (index, _, _), batch_results in zip(pending, fresh, strict=True):
            results[index] = _by_seed([*results[index], *batch_results])
        return results


def _rerun_target(rerun: str | None, trials: int) -> str | None:
    """What the workers record to: a viewer's URL (spawned here for `--rerun` alone, so every
    worker streams to the same one) or the directory for the .rrd files, made here."""
    if rerun is None or not trials:
        return None
    if rerun == SPAWN:
        rerun = spawn_viewer()
    if is_url(rerun):
        print(f"rerun: {trials} trials, a recording each, streamed to {rerun}")
    else:
        Path(rerun).mkdir(parents=True, exist_ok=True)
        print(f"rerun: {trials} trials, an .rrd file each, into {rerun}")
    return rerun


def server_flags(args: argparse.Namespace) -> list[str]:
    """The model flags given to eval, for the codriver-server it starts."""
    given = []
    for flag, _, _ in SERVER_FLAGS:
        value = getattr(args, flag.removeprefix("--").replace("-", "_"))
        if value is not None:
            given += [flag, str(value)]
    return given


def _advisor_list(text: str) -> tuple[str | None, ...]:
    """`none,oracle` -> (None, "oracle"): the generalization suite's advisors, None alone."""
    names = [name.strip() for name in text.split(",")]
    unknown = [name for name in names if name not in ("none", *BACKENDS)]
    if unknown or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(
            f"want distinct names of none, {', '.join(BACKENDS)}; got {text!r}"
        )
    return tuple(None if name == "none" else name for name in names)


def _set_number(text: str) -> int:
    number = int(text)
    if number < 0:
        raise argparse.ArgumentTypeError(f"a scene set is 0 or more, got {number}")
    return number


def _by_seed(results: Iterable[TrialResult]) -> list[TrialResult]:
    return sorted(results, key=lambda result: result.seed)
