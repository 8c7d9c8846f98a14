"""`codriver-car judge`: which advisor and prompt agree with my hallway's labels?

Replays recorded frames (MCAP drives, dataset folders or routes) through one or more real
`codriver-server`s, each started here with the flags given to `--advisor`, or a running one
with `--connect`, and scores their answers against the labels (docs/recordings.md): agreement
with its 95 % interval, the confusion matrix, answers without a direction, latency, and a
contact sheet of the frames each got wrong. Several advisors come side by side in one table,
as in the paper's comparison of prompts and models.

    codriver-car judge drive.mcap --advisor "cot=--backend openai --model M --prompt cot" \\
        --advisor "naive=--backend openai --model M --prompt naive" --out judged/
"""

from __future__ import annotations

import argparse
import contextlib
import json
import shlex
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shared import DEFAULT_PREFIX, CodriverError, Keys, SessionConfig, open_session

DEFAULT_ADVISOR = "vision=--backend vision"


@dataclass(frozen=True, slots=True)
class AdvisorSpec:
    """An advisor to judge: its name in the table and the `codriver-server` flags that make
    it (none: the server at `--connect`)."""

    name: str
    flags: tuple[str, ...]


def parse_advisor(text: str) -> AdvisorSpec:
    """`NAME=FLAGS` or just `FLAGS` (then the flags name it), e.g. `cot=--backend openai`."""
    name, sep, flags = text.partition("=")
    if not sep or name.strip().startswith("-"):
        name, flags = text, text
    try:
        parsed = tuple(shlex.split(flags))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"--advisor {text!r}: {err}") from None
    if not parsed or not name.strip():
        raise argparse.ArgumentTypeError(
            f"--advisor {text!r}: give NAME=FLAGS, e.g. {DEFAULT_ADVISOR!r}"
        )
    return AdvisorSpec(name.strip(), parsed)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "judge",
        help="score advisors against the labels of recorded frames",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "recordings", nargs="+", type=Path, metavar="RECORDING",
        help="an .mcap drive, a dataset folder, or one route folder",
    )  # fmt: skip
    parser.add_argument(
        "--advisor", action="append", type=parse_advisor, metavar="NAME=FLAGS",
        help=f"an advisor to start with these codriver-server flags (repeatable; default "
        f"{DEFAULT_ADVISOR!r})",
    )  # fmt: skip
    parser.add_argument(
        "--connect", metavar="ENDPOINT",
        help="judge the server already running at this zenoh endpoint instead",
    )  # fmt: skip
    parser.add_argument("--prefix", default=DEFAULT_PREFIX, help="key prefix of --connect's server")
    parser.add_argument(
        "--every", type=int, default=5, metavar="N",
        help="judge every Nth frame (30 frames/s recordings change little frame to frame)",
    )  # fmt: skip
    parser.add_argument("--max-frames", type=int, metavar="N", help="at most N frames in all")
    parser.add_argument(
        "--timeout", type=float, default=60.0, metavar="S",
        help="seconds to wait for each answer before counting it as none",
    )  # fmt: skip
    parser.add_argument(
        "--out", type=Path, metavar="DIR",
        help="write results.json and a contact sheet of each advisor's wrong frames here",
    )  # fmt: skip
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from phone_side.lab.judging.recordings import read_recording
    from phone_side.lab.judging.scoring import (
        by_recording_table,
        confusion_table,
        contact_sheet,
        table,
    )

    if args.every < 1 or (args.max_frames is not None and args.max_frames < 1):
        print("codriver-car judge: error: --every and --max-frames must be >= 1")
        return 2
    if args.connect and args.advisor:
        print("codriver-car judge: error: give --advisor (servers started here) or --connect")
        return 2
    try:
        recordings = [read_recording(path) for path in args.recordings]
        if args.out is not None and args.out.exists() and any(args.out.iterdir()):
            raise CodriverError(f"{args.out} exists and is not empty; judge into a new folder")
        advisors = _advisors(args)
        scores = []
        for spec in advisors:
            print(f"judging {spec.name} ...", flush=True)
            scores.append(_judge(spec, recordings, args))
    except (CodriverError, OSError) as err:
        print(f"codriver-car judge: error: {err}")
        return 2
    labels = ", ".join(sorted({f"{r.name} ({r.labels})" for r in recordings}))
    print(f"\nlabels: {labels}\n")
    print(table(scores))
    if len(recordings) > 1:
        print("\n" + by_recording_table(scores))
    for score in scores:
        print("\n" + confusion_table(score))
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        for i, score in enumerate(scores):
            sheet = args.out / f"wrong-{i + 1}-{_file_name(score.advisor)}.png"
            shown = contact_sheet(score, sheet)
            if shown:
                print(f"{score.advisor}: {shown} wrong frames in {sheet}")
        results = {"recordings": [str(p) for p in args.recordings], "every": args.every}
        results["advisors"] = [s.as_dict() for s in scores]
        (args.out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    return 0


def _advisors(args: argparse.Namespace) -> list[AdvisorSpec]:
    if args.connect:
        return [AdvisorSpec(f"server at {args.connect}", ())]
    return args.advisor or [parse_advisor(DEFAULT_ADVISOR)]


def _judge(spec: AdvisorSpec, recordings: list[Any], args: argparse.Namespace) -> Any:
    from phone_side.car.advisor_link import ZenohLink
    from phone_side.lab.judging.asking import Asker
    from phone_side.lab.judging.scoring import Score

    score = Score(spec.name)
    with _server(spec, args) as (endpoint, prefix, alive), contextlib.ExitStack() as stack:
        session = stack.enter_context(open_session(SessionConfig(connect=(endpoint,))))
        link = stack.enter_context(ZenohLink(session, "judge", keys=Keys(prefix), jpeg_quality=90))
        asker = Asker(link, timeout_s=args.timeout, alive=alive)
        if not asker.wait_for_advisor(min(args.timeout, 30.0)):
            raise CodriverError(f"{spec.name}: no advisor subscribes at {endpoint} (--prefix?)")
        budget = args.max_frames
        for recording in recordings:
            frames = recording.frames[:: args.every]
            if budget is not None:
                frames, budget = frames[:budget], max(0, budget - len(frames))
            score.verdicts.extend(asker.ask_all(frames, recording.camera_profile))
    return score


@contextlib.contextmanager
def _server(
    spec: AdvisorSpec, args: argparse.Namespace
) -> Iterator[tuple[str, str, Callable[[], bool] | None]]:
    """The endpoint and key prefix to judge at, `--connect`'s or a server's started here, and
    for the latter how to tell it still runs."""
    from phone_side.lab.evaluation.server_process import ServerProcess, free_local_endpoint

    if not spec.flags:
        yield args.connect, args.prefix, None
        return
    endpoint = free_local_endpoint()
    flags = [*spec.flags, "--listen", endpoint, "--http", "off", "--prefix", "judge"]
    with ServerProcess([*flags, "--server-id", "judge", "--log-level", "WARNING"]) as server:
        yield endpoint, "judge", server.alive


def _file_name(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "-" for c in text)[:60]
