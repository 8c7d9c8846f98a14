"""What the answers' vote costs the control tick: `InstructionCache.current()` per call, with the
first command by the vote (`--first-command vote`, the default) and the newest answer's
(`newest`), holding as many answers as an instant advisor leaves at 10 frames a second within
the max age (120 at 12 s), misread ones among them, in one run.

    python -m bench.instruction_cache [--answers 120] [--calls 20000] [--json]
"""

from __future__ import annotations

import argparse
import time
from typing import Any

from bench.report import add_json_flag, emit_json, percentiles_ms, print_table
from phone_side.car.instruction_cache import InstructionCache
from shared import Command, Instruction, ManualClock

VEHICLE = "bench-car"
SEND_GAP_NS = 100_000_000  # 10 frames a second


def filled_cache(answers: int, vote_first: bool) -> InstructionCache:
    """A cache holding `answers` answers about one group, every fifth of them misread, each
    naming the next decision too, as the oracle's do."""
    clock = ManualClock()
    cache = InstructionCache(
        VEHICLE, clock, max_age_s=12.0, agreement=0.5, vote_first=vote_first, max_send_hz=30.0
    )
    for seq in range(1, answers + 1):
        clock.advance_ns(SEND_GAP_NS)
        t_capture_ns = clock.now_ns()
        cache.note_sent(seq, t_capture_ns, odometer_m=0.01 * seq)
        command = Command.RIGHT if seq % 5 == 0 else Command.LEFT
        answer = Instruction(
            vehicle=VEHICLE, frame_seq=seq, t_capture_ns=t_capture_ns, command=command,
            valid_for_m=5.0, then_command=Command.RIGHT, then_valid_for_m=8.0, backend="bench",
            model="bench", server="bench", t_server_recv_ns=0, t_server_done_ns=1,
        )  # fmt: skip
        cache.offer(answer)
    return cache


def time_calls(cache: InstructionCache, odometer_m: float, calls: int) -> list[int]:
    samples = []
    for _ in range(calls):
        start_ns = time.perf_counter_ns()
        cache.current(odometer_m)
        samples.append(time.perf_counter_ns() - start_ns)
    return samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--answers", type=int, default=120)
    parser.add_argument("--calls", type=int, default=20000)
    add_json_flag(parser)
    args = parser.parse_args()
    rows: list[tuple[str, str, float | str, float | str]] = []
    figures: dict[str, Any] = {}
    for where, odometer_m in (("first command", 1.3), ("next decision", 7.0)):
        p50: dict[str, float] = {}
        for mode in ("newest", "vote"):
            cache = filled_cache(args.answers, vote_first=mode == "vote")
            stats = percentiles_ms(time_calls(cache, odometer_m, args.calls))
            p50[mode] = stats["p50_ms"]
            figures[f"{where} {mode}"] = stats
            rows.append((where, mode, stats["p50_ms"] * 1e3, stats["p99_ms"] * 1e3))
        rows.append((where, "vote / newest", f"{p50['vote'] / p50['newest']:.1f}x", ""))
    print_table(
        f"InstructionCache.current() with {args.answers} answers held",
        ("where the car is", "first command", "p50 us", "p99 us"),
        rows,
    )
    emit_json(args, figures)


if __name__ == "__main__":
    main()
