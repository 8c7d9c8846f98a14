"""The instruction cache: every acceptance rule, and properties over any interleaving of sends,
replies (out of order, duplicated, forged, replayed), and clock advances."""

from __future__ import annotations

from dataclasses import replace

import pytest
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from phone_side.car.instruction_cache import Held, InstructionCache
from shared import Command, Instruction, ManualClock, encode
from tests.car.helpers import VEHICLE, instruction_for

MAX_AGE_S = 1.0
MS = 1_000_000


def make_cache(clock: ManualClock) -> InstructionCache:
    return InstructionCache(VEHICLE, clock, max_age_s=MAX_AGE_S)


def test_accepts_an_answer_to_a_sent_frame() -> None:
    clock = ManualClock(10 * MS)
    cache = make_cache(clock)
    cache.note_sent(1, clock.now_ns())
    clock.advance_ns(100 * MS)
    assert cache.offer(instruction_for(1, 10 * MS, Command.RIGHT))
    held = cache.current()
    assert held is not None and held.command is Command.RIGHT and held.frame_seq == 1
    assert held.age_ns(clock.now_ns()) == 100 * MS


def test_advice_holds_for_the_distance_it_says_then_for_the_cars_reach() -> None:
    clock = ManualClock(10 * MS)
    cache = InstructionCache(VEHICLE, clock, max_age_s=30.0, reach_m=2.0)
    cache.note_sent(1, 10 * MS, odometer_m=5.0)
    clock.advance_ns(8000 * MS)  # a slow advisor: 8 s, while the car waited 0.5 m short
    assert cache.offer(instruction_for(1, 10 * MS, Command.RIGHT, valid_for_m=3.0))
    assert cache.current(odometer_m=5.5) is not None, "the car has not passed the obstacles"
    held = cache.current(odometer_m=7.9)
    assert held is not None and held.left_m(7.9) == pytest.approx(0.1)
    assert cache.current(odometer_m=8.1) is None, "past where the answer holds, however fresh"
    cache.note_sent(2, 20 * MS, odometer_m=8.0)  # an answer that does not say: the car's reach
    assert cache.offer(instruction_for(2, 20 * MS, Command.LEFT))
    assert cache.current(odometer_m=9.9) is not None
    assert cache.current(odometer_m=10.1) is None
    clock.advance_ns(30_000 * MS)  # and time still ages it, standing still
    assert cache.current(odometer_m=8.0) is None


def test_an_answer_naming_the_next_decision_holds_it_from_where_the_first_ends() -> None:
    clock = ManualClock(10 * MS)
    cache = InstructionCache(VEHICLE, clock, max_age_s=30.0, reach_m=2.0)
    cache.note_sent(1, 10 * MS, odometer_m=5.0)
    clock.advance_ns(8000 * MS)
    answer = instruction_for(1, 10 * MS, Command.RIGHT, valid_for_m=3.0)
    assert cache.offer(replace(answer, then_command=Command.LEFT, then_valid_for_m=6.0))
    assert [cache.current(odometer_m=m) for m in (7.9, 8.1, 10.9, 11.1)] == [
        Held(Command.RIGHT, 1, 10 * MS, 5.0, 3.0, Held(Command.LEFT, 1, 10 * MS, 5.0, 6.0)),
        Held(Command.LEFT, 1, 10 * MS, 5.0, 6.0),
        Held(Command.LEFT, 1, 10 * MS, 5.0, 6.0),
        None,
    ]
    side = cache.side(odometer_m=9.0)
    assert side is not None and side.command is Command.LEFT, "the side in effect, not the first"
    # an answer that does not say how far its next decision holds: the car's reach beyond
    cache.note_sent(2, 20 * MS, odometer_m=11.0)
    answer = instruction_for(2, 20 * MS, Command.LEFT, valid_for_m=1.0)
    assert cache.offer(replace(answer, then_command=Command.MIDDLE))
    then = cache.current(odometer_m=13.9)
    assert then is not None and then.command is Command.MIDDLE
    assert cache.side(odometer_m=13.9) is None, "a MIDDLE in effect is no side to keep"
    assert cache.current(odometer_m=14.1) is None
    clock.advance_ns(30_000 * MS)  # time ages both parts
    assert cache.current(odometer_m=11.5) is None


def test_a_next_decision_is_used_only_as_far_as_the_held_answers_agree_on_it() -> None:
    """Three answers name LEFT for the second group, then a misread one names RIGHT: with a
    two-thirds agreement the car drives on the LEFT most of them name, until the misreadings
    are as many; the newest alone (0) would follow the misread one."""
    clock = ManualClock(10 * MS)
    cache = InstructionCache(VEHICLE, clock, max_age_s=30.0, reach_m=2.0, agreement=0.67)
    newest_alone = InstructionCache(VEHICLE, clock, max_age_s=30.0, reach_m=2.0)

    def answer(seq: int, then_command: Command) -> None:
        t_ns = seq * 100 * MS
        first = instruction_for(seq, t_ns, Command.RIGHT, valid_for_m=3.0 - 0.1 * seq)
        for judge in (cache, newest_alone):
            judge.note_sent(seq, t_ns, odometer_m=0.1 * seq)
            assert judge.offer(replace(first, then_command=then_command, then_valid_for_m=6.0))

    def commands(at_m: float) -> tuple[Command | None, Command | None]:
        held, alone = cache.current(at_m), newest_alone.current(at_m)
        return (None if held is None else held.command), (None if alone is None else alone.command)

    for seq in (1, 2, 3):
        answer(seq, Command.LEFT)
    clock.advance_ns(8000 * MS)
    assert commands(2.0) == (Command.RIGHT, Command.RIGHT), "the first part: no vote"
    assert commands(4.0) == (Command.LEFT, Command.LEFT)
    answer(4, Command.RIGHT)
    assert commands(4.0) == (Command.LEFT, Command.RIGHT), "3 of 4 still name LEFT"
    answer(5, Command.RIGHT)
    assert commands(4.0) == (None, Command.RIGHT), "3 of 5 is too few: the car waits"
    for seq in (6, 7, 8):
        answer(seq, Command.LEFT)
    held = cache.current(4.0)
    assert held is not None and (held.command, held.frame_seq) == (Command.LEFT, 8)
    assert cache.current(7.0) is None, "past where every answer holds"
    clock.advance_ns(30_000 * MS)
    assert cache.current(4.0) is None, "old answers do not vote"
    with pytest.raises(ValueError, match="agreement"):
        InstructionCache(VEHICLE, clock, max_age_s=1.0, agreement=1.5)


def test_with_vote_first_a_misread_run_does_not_turn_the_command_in_use() -> None:
    """Three answers name LEFT for the group ahead, then a run of two misread ones names RIGHT
    for the same group: voting, the car keeps the LEFT most of them name and waits on a tie;
    the newest alone follows the run. Once past the group the answers about it no longer vote,
    so a fresh answer about the next decides alone."""
    clock = ManualClock(10 * MS)
    voting = InstructionCache(VEHICLE, clock, max_age_s=30.0, agreement=0.5, vote_first=True)
    newest = InstructionCache(VEHICLE, clock, max_age_s=30.0, agreement=0.5)

    def answer(seq: int, command: Command, valid_for_m: float) -> None:
        t_ns = seq * 100 * MS
        for judge in (voting, newest):
            judge.note_sent(seq, t_ns, odometer_m=0.1 * seq)
            assert judge.offer(instruction_for(seq, t_ns, command, valid_for_m=valid_for_m))

    def commands(at_m: float) -> tuple[Command | None, Command | None]:
        def command(held: Held | None) -> Command | None:
            return None if held is None else held.command

        return command(voting.current(at_m)), command(newest.current(at_m))

    for seq in (1, 2, 3):  # the group's far side 3 m on: each holds to there
        answer(seq, Command.LEFT, 3.0 - 0.1 * seq)
    assert commands(0.5) == (Command.LEFT, Command.LEFT)
    for seq in (4, 5):
        answer(seq, Command.RIGHT, 3.0 - 0.1 * seq)
    assert commands(0.6) == (Command.LEFT, Command.RIGHT), "3 of 5 name LEFT"
    held = voting.current(0.6)
    assert held is not None and held.frame_seq == 3, "the newest of those naming it"
    answer(6, Command.RIGHT, 3.0 - 0.6)
    assert commands(0.7) == (None, Command.RIGHT), "a tie: the voting car waits"
    answer(7, Command.MIDDLE, 8.0)  # a fresh answer past the group: the hall after it is clear
    assert commands(3.5) == (Command.MIDDLE, Command.MIDDLE), "the group's answers left the vote"


def test_an_answer_outvoted_on_its_first_command_does_not_vote_on_the_next() -> None:
    """A misread scene is misread whole: after three answers naming LEFT for the first group,
    one naming MIDDLE for it (and, misread too, LEFT for the second) does not decide the
    second group alone, though the LEFT answers are older than max age when it comes (an
    8 s advisor's first answers about a group are); an answer that agrees on the first group
    decides it."""
    clock = ManualClock()
    cache = InstructionCache(VEHICLE, clock, max_age_s=2.0, agreement=0.5)

    def answer(seq: int, command: Command, then_command: Command | None) -> None:
        t_ns = seq * 100 * MS
        cache.note_sent(seq, t_ns, odometer_m=0.05 * seq)
        first = instruction_for(seq, t_ns, command, valid_for_m=3.0 - 0.05 * seq)
        then_valid_for_m = None if then_command is None else 6.0
        assert cache.offer(
            replace(first, then_command=then_command, then_valid_for_m=then_valid_for_m)
        )

    for seq in (1, 2, 3):  # the second group is not in view yet
        answer(seq, Command.LEFT, None)
    clock.advance_ns(2500 * MS)
    answer(15, Command.MIDDLE, Command.LEFT)
    assert cache.current(4.0) is None, "the outvoted answer's next decision does not vote"
    first = cache.current(1.0)
    assert first is not None and first.command is Command.MIDDLE, "the newest's own first one"
    answer(16, Command.LEFT, Command.RIGHT)
    held = cache.current(4.0)
    assert held is not None and (held.command, held.frame_seq) == (Command.RIGHT, 16)


def test_answer_latency_is_estimated_from_the_answers() -> None:
    clock = ManualClock()
    cache = make_cache(clock)
    assert cache.answer_latency_ns is None
    for seq in (1, 2):
        cache.note_sent(seq, clock.now_ns())
        clock.advance_ns(500 * MS)
        cache.offer(instruction_for(seq, clock.now_ns() - 500 * MS, None))
    assert cache.answer_latency_ns == pytest.approx(500 * MS)


@pytest.mark.parametrize(
    ("instruction", "reason"),
    [
        (instruction_for(1, 0, vehicle="car-2"), "wrong_vehicle"),
        (instruction_for(2, 0), "unknown_frame"),  # never sent
        (instruction_for(1, 5), "unknown_frame"),  # right seq, forged capture time
    ],
)
def test_rejects_and_counts_by_reason(instruction: Instruction, reason: str) -> None:
    clock = ManualClock()
    cache = make_cache(clock)
    cache.note_sent(1, 0)
    assert not cache.offer(instruction)
    assert cache.rejected[reason] == 1
    assert cache.current() is None


def test_malformed_payloads_are_counted_not_raised() -> None:
    cache = make_cache(ManualClock())
    for payload in (b"", b"\xc1", b"not msgpack at all", encode(instruction_for(1, 0))[:-3]):
        assert not cache.offer_payload(payload)
    assert cache.rejected["malformed"] == 4


def test_most_recent_wins_by_frame_not_by_arrival() -> None:
    clock = ManualClock()
    cache = make_cache(clock)
    for seq in (1, 2, 3):
        cache.note_sent(seq, clock.now_ns())
        clock.advance_ns(30 * MS)
    assert cache.offer(instruction_for(3, 60 * MS, Command.RIGHT))
    assert not cache.offer(instruction_for(1, 0, Command.LEFT))  # late answer to an older frame
    assert not cache.offer(
        instruction_for(3, 60 * MS, Command.LEFT)
    )  # duplicate of the frame in use
    assert cache.rejected["older_frame"] == 2
    held = cache.current()
    assert held is not None and held.command is Command.RIGHT


def test_stale_instruction_is_never_used() -> None:
    clock = ManualClock()
    cache = make_cache(clock)
    cache.note_sent(1, 0)
    assert cache.offer(instruction_for(1, 0))
    clock.advance_ns(1000 * MS)
    assert cache.current() is not None  # exactly max age: still usable
    clock.advance_ns(1)
    assert cache.current() is None


def test_an_answer_after_the_window_is_late_not_forged() -> None:
    clock = ManualClock()
    cache = make_cache(clock)
    cache.note_sent(1, 0)
    cache.note_sent(2, 10 * MS)
    clock.advance_s(MAX_AGE_S + 0.02)
    assert not cache.offer(instruction_for(1, 0))
    assert not cache.offer(instruction_for(2, 10 * MS))
    assert not cache.offer(instruction_for(3, 10 * MS))  # never sent
    assert not cache.offer(instruction_for(1, 20 * MS))  # outside what was sent
    assert cache.rejected["late"] == 2
    assert cache.rejected["unknown_frame"] == 2
    assert cache.current() is None


@pytest.mark.parametrize("max_age_s", [0.3, 30.0, 300.0])
def test_the_window_covers_the_max_age_at_the_fastest_send_rate(max_age_s: float) -> None:
    clock = ManualClock()
    cache = InstructionCache(VEHICLE, clock, max_age_s=max_age_s, max_send_hz=30.0)
    sends = round(max_age_s * 30)
    for seq in range(1, sends + 1):
        cache.note_sent(seq, clock.now_ns())
        clock.advance_s(1 / 30)
    clock.advance_s(max_age_s - sends / 30)  # the first frame is exactly max age old now
    assert cache.offer(instruction_for(1, 0, Command.RIGHT))


def test_an_answer_frees_every_older_frame_in_flight() -> None:
    """A server that drops superseded frames answers only the newest: the slots of the
    frames it dropped are free as soon as that answer comes, not at max age."""
    clock = ManualClock()
    cache = make_cache(clock)
    for seq in (1, 2, 3, 4):
        cache.note_sent(seq, clock.now_ns())
        clock.advance_ns(30 * MS)
    assert cache.unanswered() == 4
    assert cache.offer(instruction_for(3, 60 * MS, Command.LEFT))
    assert cache.unanswered() == 1  # only frame 4, sent after the one answered


def test_nil_command_refreshes_liveness_only() -> None:
    clock = ManualClock()
    cache = make_cache(clock)
    cache.note_sent(1, 0)
    cache.note_sent(2, 10 * MS)
    assert cache.offer(instruction_for(1, 0, Command.LEFT))
    clock.advance_ns(50 * MS)
    assert cache.offer(instruction_for(2, 10 * MS, None))
    assert cache.last_answer_ns == 50 * MS
    held = cache.current()
    assert held is not None and held.command is Command.LEFT and held.frame_seq == 1


def test_answers_free_inflight_slots_and_old_frames_stop_counting() -> None:
    clock = ManualClock()
    cache = make_cache(clock)
    cache.note_sent(1, 0)
    cache.note_sent(2, 0)
    assert cache.unanswered() == 2
    cache.offer(instruction_for(1, 0))
    assert cache.unanswered() == 1
    cache.offer(instruction_for(2, 0))
    assert cache.unanswered() == 0
    cache.note_sent(3, clock.now_ns())
    clock.advance_s(MAX_AGE_S + 0.001)  # a dead advisor must not block sending forever
    assert cache.unanswered() == 0


def test_an_evaluation_can_hold_an_answer_for_injected_latency() -> None:
    """The eval keeps an answer until t_capture + latency on its clock, then offers it."""
    clock = ManualClock()
    cache = make_cache(clock)
    latency_ns = 700 * MS
    cache.note_sent(1, 0)
    answer = instruction_for(1, 0, Command.RIGHT)  # arrived at once, held by the eval
    clock.advance_ns(latency_ns)
    assert cache.offer(answer)
    held = cache.current()
    assert held is not None and held.age_ns(clock.now_ns()) == latency_ns


def test_clear_forgets_the_episode() -> None:
    clock = ManualClock()
    cache = make_cache(clock)
    cache.note_sent(1, 0)
    cache.offer(instruction_for(1, 0))
    cache.clear()
    assert cache.current() is None
    assert not cache.offer(instruction_for(1, 0))
    assert cache.rejected["late"] == 1  # a frame of the episode before: sent, but gone


commands = st.sampled_from([Command.LEFT, Command.MIDDLE, Command.RIGHT, None])


class CacheMachine(RuleBasedStateMachine):
    """A model written straight from the issue's rules, run against the cache."""

    @initialize()
    def setup(self) -> None:
        self.clock = ManualClock(1_000 * MS)
        self.window_ns = round(MAX_AGE_S * 1e9)
        self.cache = make_cache(self.clock)
        self.sent: list[tuple[int, int]] = []
        self.seq = 0
        self.answered_upto = 0  # the newest frame answered (any answer frees the older ones)
        self.in_use: tuple[int, int, Command] | None = None  # newest accepted commanded frame

    def _known(self, seq: int, t_capture_ns: int) -> bool:
        recent = self.clock.now_ns() - t_capture_ns <= self.window_ns
        return (seq, t_capture_ns) in self.sent and recent

    def _offer_and_check(self, seq: int, t_ns: int, command: Command | None, vehicle: str) -> None:
        known = vehicle == VEHICLE and self._known(seq, t_ns)
        expect = known and (self.in_use is None or seq > self.in_use[0])
        before = dict(self.cache.rejected)
        accepted = self.cache.offer(instruction_for(seq, t_ns, command, vehicle))
        assert accepted == expect
        if known:
            self.answered_upto = max(self.answered_upto, seq)
        if accepted and command is not None:
            self.in_use = (seq, t_ns, command)
        if vehicle == VEHICLE and (seq, t_ns) in self.sent and not known:
            assert self.cache.rejected["late"] == before["late"] + 1  # sent, left the window

    @rule()
    def send(self) -> None:
        self.seq += 1
        self.sent.append((self.seq, self.clock.now_ns()))
        self.cache.note_sent(self.seq, self.clock.now_ns())

    @rule(delta_ms=st.integers(0, 700))
    def advance(self, delta_ms: int) -> None:
        self.clock.advance_ns(delta_ms * MS)

    @precondition(lambda self: self.sent)
    @rule(data=st.data(), command=commands)
    def reply(self, data: st.DataObject, command: Command | None) -> None:
        """An answer to any frame ever sent: in order, out of order, duplicated, or replayed."""
        seq, t_ns = data.draw(st.sampled_from(self.sent))
        self._offer_and_check(seq, t_ns, command, VEHICLE)

    @precondition(lambda self: self.sent)
    @rule(data=st.data(), command=commands)
    def reply_for_another_vehicle(self, data: st.DataObject, command: Command | None) -> None:
        seq, t_ns = data.draw(st.sampled_from(self.sent))
        self._offer_and_check(seq, t_ns, command, "car-2")

    @rule(seq=st.integers(0, 40), t_offset_ms=st.integers(-3000, 10), command=commands)
    def forged(self, seq: int, t_offset_ms: int, command: Command | None) -> None:
        t_ns = max(0, self.clock.now_ns() + t_offset_ms * MS)
        self._offer_and_check(seq, t_ns, command, VEHICLE)

    @rule(payload=st.binary(max_size=40))
    def garbage(self, payload: bytes) -> None:
        before = self.cache.rejected["malformed"]
        assert not self.cache.offer_payload(payload)
        assert self.cache.rejected["malformed"] == before + 1

    @invariant()
    def unanswered_counts_the_frames_after_the_newest_answer(self) -> None:
        now_ns = self.clock.now_ns()
        waiting = [
            seq
            for seq, t_ns in self.sent
            if seq > self.answered_upto and now_ns - t_ns <= self.window_ns
        ]
        assert self.cache.unanswered() == len(waiting)

    @invariant()
    def command_in_use_answers_the_newest_accepted_frame_and_is_fresh(self) -> None:
        held = self.cache.current()
        fresh = self.in_use is not None and (
            self.clock.now_ns() - self.in_use[1] <= round(MAX_AGE_S * 1e9)
        )
        if not fresh:
            assert held is None
            return
        assert self.in_use is not None and held is not None
        assert (held.frame_seq, held.t_capture_ns, held.command) == self.in_use
        assert held.age_ns(self.clock.now_ns()) <= round(MAX_AGE_S * 1e9)


CacheMachine.TestCase.settings = settings(max_examples=300, stateful_step_count=40, deadline=None)
test_cache_properties = CacheMachine.TestCase
