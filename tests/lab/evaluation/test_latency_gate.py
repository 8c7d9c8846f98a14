"""The latency model: never early, waits for late answers, flips at the given rate."""

from __future__ import annotations

import threading
import time
from dataclasses import replace

from hypothesis import given, settings
from hypothesis import strategies as st

from phone_side.lab.evaluation.latency import LatencyGate
from shared import Command, Instruction

MS = 1_000_000


def _answer(seq: int, t_ns: int, command: Command | None = Command.LEFT) -> Instruction:
    return Instruction(
        vehicle="car", frame_seq=seq, t_capture_ns=t_ns, command=command, backend="t",
        model="m", server="s", t_server_recv_ns=0, t_server_done_ns=0,
    )  # fmt: skip


@settings(max_examples=200, deadline=None)
@given(
    latency_ms=st.integers(0, 3000),
    frames=st.lists(st.integers(0, 5000), min_size=1, max_size=20, unique=True),
    steps_ms=st.lists(st.integers(1, 400), min_size=1, max_size=40),
)
def test_an_answer_is_never_released_before_capture_plus_latency(
    latency_ms: int, frames: list[int], steps_ms: list[int]
) -> None:
    gate = LatencyGate(latency_ms / 1000, wait_timeout_s=0.01)
    for seq, t_ms in enumerate(sorted(frames)):
        gate.sent(seq, t_ms * MS)
        gate.arrived(_answer(seq, t_ms * MS))
    now_ns = 0
    released: set[int] = set()
    for step in steps_ms:
        now_ns += step * MS
        for answer in gate.release(now_ns):
            assert answer.t_capture_ns + latency_ms * MS <= now_ns
            released.add(answer.frame_seq)
    due = {seq for seq, t_ms in enumerate(sorted(frames)) if (t_ms + latency_ms) * MS <= now_ns}
    assert released == due
    assert gate.lost == 0


def test_the_simulation_waits_for_an_answer_that_is_late_in_wall_time() -> None:
    gate = LatencyGate(0.5, wait_timeout_s=5)
    gate.sent(1, 0)
    assert gate.release(400 * MS) == []  # not due yet: no waiting
    late = threading.Timer(0.2, gate.arrived, args=(_answer(1, 0, Command.RIGHT),))
    late.start()
    released = gate.release(500 * MS)  # due now: blocks until the timer delivers
    late.join()
    assert [a.command for a in released] == [Command.RIGHT]


def test_a_frame_never_answered_counts_as_lost() -> None:
    gate = LatencyGate(0.0, wait_timeout_s=0.05)
    gate.sent(1, 0)
    assert gate.release(1) == []
    assert gate.lost == 1 and gate.pending == 0


def test_answers_to_frames_not_sent_are_ignored() -> None:
    gate = LatencyGate(0.0, wait_timeout_s=0.01)
    gate.arrived(_answer(9, 0))
    assert gate.release(10**12) == [] and gate.pending == 0


def test_error_rate_flips_to_another_command_at_about_that_rate() -> None:
    gate = LatencyGate(0.0, error_rate=0.3, seed=4)
    n = 2000
    for seq in range(n):
        gate.sent(seq, seq)
        gate.arrived(_answer(seq, seq, Command.MIDDLE))
    released = gate.release(10**12)
    flipped = [a for a in released if a.command is not Command.MIDDLE]
    assert len(released) == n and gate.flipped == len(flipped)
    assert 0.25 < len(flipped) / n < 0.35
    assert {a.command for a in flipped} == {Command.LEFT, Command.RIGHT}


def test_nil_answers_are_never_flipped() -> None:
    gate = LatencyGate(0.0, error_rate=1.0)
    gate.sent(1, 0)
    gate.arrived(_answer(1, 0, None))
    assert [a.command for a in gate.release(1)] == [None]


def test_errors_in_runs_keep_the_rate_and_come_in_runs_of_about_that_length() -> None:
    """20 % wrong in runs of about 1 s, answers every 0.1 s of capture time for 2,000 s:
    each run is wrong the same way all along, and runs last about a second."""
    gate = LatencyGate(0.0, error_rate=0.2, error_run_s=1.0, seed=3)
    period_ns = 100 * MS
    n = 20_000
    for seq in range(n):
        gate.sent(seq, seq * period_ns)
        gate.arrived(_answer(seq, seq * period_ns, Command.MIDDLE))
    wrong = [a.command for a in gate.release(10**15)]
    share = sum(c is not Command.MIDDLE for c in wrong) / n
    assert 0.16 < share < 0.24
    lengths = []
    length = 0
    for previous, command in zip([Command.MIDDLE, *wrong], [*wrong, Command.MIDDLE], strict=True):
        if command is not Command.MIDDLE:
            length += 1
            assert previous in (Command.MIDDLE, command)  # a run is wrong one way throughout
        elif length:
            lengths.append(length)
            length = 0
    mean_run_s = sum(lengths) / len(lengths) * period_ns / 1e9
    assert 0.8 < mean_run_s < 1.3, mean_run_s
    assert gate.flipped == sum(lengths)


def test_a_misreading_turns_the_next_decision_too() -> None:
    gate = LatencyGate(0.0, error_rate=1.0, seed=5)
    for seq in range(20):
        gate.sent(seq, seq * MS)
        answer = _answer(seq, seq * MS, Command.LEFT)
        gate.arrived(replace(answer, valid_for_m=1.0, then_command=Command.RIGHT))
    commands = list(Command)
    for answer in gate.release(10**12):
        assert answer.command is not None and answer.then_command is not None
        assert answer.command is not Command.LEFT
        step = commands.index(answer.command) - commands.index(Command.LEFT)
        assert commands.index(answer.then_command) == (commands.index(Command.RIGHT) + step) % 3


def test_a_new_episode_starts_the_run_chain_afresh() -> None:
    gate = LatencyGate(0.0, error_rate=0.5, error_run_s=1000.0, seed=1)
    seen = set()
    for _ in range(40):  # runs far longer than an episode: each starts on its own odds
        gate.clear()
        gate.sent(1, 0)
        gate.arrived(_answer(1, 0, Command.MIDDLE))
        seen.add(gate.release(1)[0].command)
    assert seen == {Command.LEFT, Command.MIDDLE, Command.RIGHT}


def test_an_episode_replays_by_its_seed_whatever_ran_before() -> None:
    def episode(gate: LatencyGate, seed: int) -> list[Command | None]:
        gate.clear(seed)
        for seq in range(1, 30):
            gate.sent(seq, seq * 10**8)
            gate.arrived(_answer(seq, seq * 10**8, Command.MIDDLE))
        return [answer.command for answer in gate.release(10**12)]

    fresh, used = (LatencyGate(0.0, error_rate=0.3, error_run_s=0.5) for _ in range(2))
    episode(used, 1)
    assert episode(fresh, 7) == episode(used, 7)
    assert set(episode(fresh, 7)) > {Command.MIDDLE}, "it misreads some"


def test_a_lognormal_latency_has_the_median_and_p90_asked_for() -> None:
    gate = LatencyGate(4.0, latency_p90_s=8.0, seed=2)
    for seq in range(4000):
        gate.sent(seq, 0)
        gate.arrived(_answer(seq, 0))
    released = gate.release(3 * 10**9)  # at 3 s: only the answers drawn shorter than that
    assert all(latency <= 3.0 for latency in gate.latencies_s)
    assert 0.25 < len(released) / 4000 < 0.40  # a lognormal(4 s, p90 8 s) is below 3 s ~32 %
    gate.release(10**15)
    latencies = sorted(gate.latencies_s)
    assert abs(latencies[2000] - 4.0) < 0.25 and abs(latencies[3600] - 8.0) < 0.6


def test_a_measured_latency_is_the_advisors_real_time() -> None:
    gate = LatencyGate(0.0, measured=True, wait_timeout_s=5)
    gate.sent(1, 0)
    late = threading.Timer(0.3, gate.arrived, args=(_answer(1, 0, Command.RIGHT),))
    late.start()
    assert gate.release(100 * MS) == []  # waits for it, then finds it due at about 0.3 s
    late.join()
    (answer,) = gate.release(2000 * MS)
    (latency_s,) = gate.latencies_s
    assert answer.command is Command.RIGHT and 0.28 < latency_s < 1.0


def test_a_paced_gate_never_waits_and_releases_an_answer_after_its_real_time() -> None:
    """Paced (the simulation held to the wall clock), a frame in flight is not due yet: the
    car goes on sending; its answer is used once the clock passes capture + its real time."""
    gate = LatencyGate(0.0, paced=True, wait_timeout_s=0.5)
    gate.sent(1, 0)
    started = time.monotonic()
    assert gate.release(10**12) == []  # in flight, however late the clock: no wait
    assert time.monotonic() - started < 0.2 and gate.pending == 1 and gate.lost == 0
    time.sleep(0.1)
    gate.arrived(_answer(1, 0, Command.RIGHT))
    assert gate.release(50 * MS) == []  # answered after >= 0.1 s: not due at 0.05 s
    (answer,) = gate.release(10**12)
    assert answer.command is Command.RIGHT and 0.09 < gate.latencies_s[0] < 1.0
    gate.sent(2, 0)
    time.sleep(0.6)
    assert gate.release(10**12) == [] and gate.lost == 1  # never answered: lost after the timeout


def test_frames_a_newer_answer_overtook_are_dropped_without_a_wait() -> None:
    gate = LatencyGate(0.1, wait_timeout_s=30.0)
    for seq in (1, 2, 3):
        gate.sent(seq, seq * MS)
    gate.arrived(_answer(3, 3 * MS))  # the server dropped 1 and 2 (a newer frame superseded them)
    started = time.monotonic()
    released = gate.release(10**9)
    assert [a.frame_seq for a in released] == [3] and gate.lost == 2
    assert time.monotonic() - started < 5.0, "waited for frames that were dropped"
