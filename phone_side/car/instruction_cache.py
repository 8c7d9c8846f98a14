"""The instruction cache: which advisor command the car may use right now, judged on its clock.

Rules (design brief section 3, docs/protocol.md):
- accept an Instruction only if it is for this vehicle, names a `(frame_seq, t_capture_ns)` this
  car published within the recent window, and answers a frame newer than the one in use;
- an answer to frame N frees the in-flight slot of N and of every older frame still waiting: a
  server may drop superseded frames without answering them, and an answer to an older frame
  could not be used any more anyway;
- the window is the max age: an answer that comes when its frame has left it is `late`, counted
  and logged as such and never used (the car did send that frame; it is not a forgery);
- reject everything else and count it by reason (wrong_vehicle, unknown_frame, older_frame,
  malformed);
- age = clock now - t_capture_ns; an instruction older than max_age is never used;
- distance: an instruction holds for the metres its answer says (`valid_for_m`: the obstacles
  it is about are passed by then), or the car's own reach when it does not say, counted on the
  car's odometer from its frame's capture; past that it is never used, however fresh;
- an answer that names the next decision (`then_command`) holds that command from where its
  first one ends up to `then_valid_for_m` (or the car's reach beyond), so the car need not wait
  for a fresh answer at each decision; with an `agreement` share, that next decision is used
  only where at least that share of the answers still holding a command at the car's position
  name the same one (the most named, then), since a misread answer would otherwise decide a
  group on its own; an answer whose first command was outvoted where its frame was taken
  (a misread scene is misread whole) does not vote on the next decision; with `vote_first`,
  the first command is chosen by the vote too, not the newest answer's alone, since a VLM
  misreads a scene in runs and a run's answers come one after another;
- a nil command refreshes advisor liveness and changes no command.

The cache is single-threaded: the control loop offers payloads it drained from the link. It
does no waiting of its own, so an evaluation that injects advisor latency holds an instruction
until `t_capture_ns + latency` on its clock and only then offers it.
"""

from __future__ import annotations

import collections
import dataclasses
import itertools
import logging
import math
from dataclasses import dataclass

from shared import Clock, Command, Instruction, ProtocolError, decode_as

log = logging.getLogger(__name__)

REJECT_REASONS = ("wrong_vehicle", "unknown_frame", "late", "older_frame", "malformed")
# The car sends at most one frame per control tick; memory for a window at this rate.
MAX_SEND_HZ = 100.0
LATENCY_SMOOTHING = 0.2  # weight of the newest answer's latency in the running estimate


@dataclass(frozen=True, slots=True)
class Held:
    """The instruction in use: its command, the frame it answers, where that frame was taken
    (odometer reading) and how far past there the command holds; `then`: the next decision the
    same answer named, holding from there on; `outvoted`: where its frame was taken, the
    answers held then named another command more often than this one's (a misread scene, so
    its next decision does not vote)."""

    command: Command
    frame_seq: int
    t_capture_ns: int
    odometer_m: float = 0.0
    reach_m: float = math.inf
    then: Held | None = None
    outvoted: bool = False

    def age_ns(self, now_ns: int) -> int:
        return now_ns - self.t_capture_ns

    def left_m(self, odometer_m: float) -> float:
        """Metres the command still holds for, at odometer reading `odometer_m`."""
        return self.reach_m - (odometer_m - self.odometer_m)


@dataclass(slots=True)
class _Sent:
    """A frame sent: where it was taken (odometer reading), and whether it was answered."""

    odometer_m: float
    answered: bool = False


class SentFrames:
    """The frames this car published within the recent window, and which are still unanswered.

    Keyed by the exact `(seq, t_capture_ns)` pair, so an instruction naming a frame we never
    sent is recognised as unknown. Frames leave in send order (seq and capture time both
    increase); what left is summed up by the first and the newest forgotten frame, so an answer
    to one of them is known as late, not taken for a forgery (a forgery inside those ranges
    counts as late too; neither is ever used). `max_send_hz` sizes the memory
    so that the count never cuts a frame out before the window does.
    """

    def __init__(self, window_ns: int, max_send_hz: float = MAX_SEND_HZ) -> None:
        if window_ns <= 0:
            raise ValueError("window_ns must be > 0")
        if max_send_hz <= 0:
            raise ValueError("max_send_hz must be > 0")
        self.window_ns = window_ns
        self._sent: collections.OrderedDict[tuple[int, int], _Sent] = collections.OrderedDict()
        self.max_frames = math.ceil(window_ns / 1e9 * max_send_hz) + 1
        self._first: tuple[int, int] | None = None
        self._newest_forgotten: tuple[int, int] | None = None

    def note_sent(self, seq: int, t_capture_ns: int, odometer_m: float = 0.0) -> None:
        self._sent[(seq, t_capture_ns)] = _Sent(odometer_m)
        if self._first is None:
            self._first = (seq, t_capture_ns)
        while len(self._sent) > self.max_frames:
            self._forget()

    def prune(self, now_ns: int) -> None:
        """Forget frames captured more than a window ago (they are in send order)."""
        while self._sent:
            _, t_capture_ns = next(iter(self._sent))
            if now_ns - t_capture_ns <= self.window_ns:
                break
            self._forget()

    def forget_all(self) -> None:
        while self._sent:
            self._forget()

    def _forget(self) -> None:
        self._newest_forgotten, _ = self._sent.popitem(last=False)

    def odometer_at(self, seq: int, t_capture_ns: int) -> float:
        """The odometer reading when a known frame was taken."""
        return self._sent[(seq, t_capture_ns)].odometer_m

    def knows(self, seq: int, t_capture_ns: int) -> bool:
        return (seq, t_capture_ns) in self._sent

    def forgot(self, seq: int, t_capture_ns: int) -> bool:
        """The pair lies among the frames sent and since forgotten (between the first and the
        newest forgotten one, in both seq and capture time)."""
        first, newest = self._first, self._newest_forgotten
        if first is None or newest is None:
            return False
        return first[0] <= seq <= newest[0] and first[1] <= t_capture_ns <= newest[1]

    def mark_answered(self, seq: int) -> None:
        """Free frame `seq` and every older one still waiting."""
        for (sent_seq, _), sent in self._sent.items():
            if sent_seq > seq:
                break
            sent.answered = True

    def unanswered(self, now_ns: int, timeout_ns: int) -> int:
        """Frames still waiting for an answer; one older than `timeout_ns` stops counting."""
        return sum(
            1
            for (_, t_capture_ns), sent in self._sent.items()
            if not sent.answered and now_ns - t_capture_ns <= timeout_ns
        )


class InstructionCache:
    """Holds the instruction in use; every judgement uses the injected clock."""

    def __init__(
        self,
        vehicle: str,
        clock: Clock,
        *,
        max_age_s: float,
        reach_m: float = math.inf,
        max_send_hz: float = MAX_SEND_HZ,
        use_then: bool = True,
        agreement: float = 0.0,
        vote_first: bool = False,
    ) -> None:
        if max_age_s <= 0:
            raise ValueError("max_age_s must be > 0")
        if not reach_m > 0:
            raise ValueError("reach_m must be > 0")
        if not 0.0 <= agreement <= 1.0:
            raise ValueError("agreement must be in [0, 1]")
        self.vehicle = vehicle
        self.clock = clock
        self.max_age_ns = round(max_age_s * 1e9)
        self.reach_m = reach_m  # for answers that do not say how far they hold
        self.max_send_hz = max_send_hz
        self.use_then = use_then  # False: an answer's next decision is not held
        self.agreement = agreement  # 0: the newest answer's next decision alone
        self.vote_first = vote_first  # the first command by the vote too
        # Remember sent frames for as long as an answer to them could still be used.
        self.sent = SentFrames(self.max_age_ns, max_send_hz)
        # the answers with a command, newest last (the one in use): those within max age vote;
        # all judge whether a new one is outvoted, since the first answers about a group may
        # be older than max age by the time the answer to its last frame comes
        self._answers: collections.deque[Held] = collections.deque(maxlen=self.sent.max_frames)
        self.rejected: collections.Counter[str] = collections.Counter(
            {r: 0 for r in REJECT_REASONS}
        )
        self.accepted = 0
        self.last_answer_ns: int | None = None  # car clock when the advisor last answered
        # how long answers take (capture to arrival, smoothed), to spread frames in flight
        self.answer_latency_ns: float | None = None
        self.answered_odometer_m: float | None = None  # where the newest answer's frame was taken
        self._side: Held | None = None  # the newest LEFT / RIGHT held, for `side()`
        self._logged_causes: set[str] = set()

    def clear(self) -> None:
        """Forget the instruction in use, the frames in flight and how long answers took (a
        new episode starts as the first did, so it replays alone); counters stay, and answers
        to the frames of earlier episodes are still known as late."""
        self._side = None
        self.answer_latency_ns = None
        self.answered_odometer_m = None
        self._answers.clear()
        self.sent.forget_all()

    def note_sent(self, seq: int, t_capture_ns: int, odometer_m: float = 0.0) -> None:
        """Record a frame handed to the link, before it can possibly be answered, with the
        odometer reading where it was taken."""
        self.sent.note_sent(seq, t_capture_ns, odometer_m)

    def offer_payload(self, payload: bytes) -> Instruction | None:
        """Decode and offer one payload from the instruction key; the instruction if accepted
        (a drive log records the answers)."""
        try:
            instruction = decode_as(payload, Instruction)
        except ProtocolError as err:
            self._reject("malformed", f"malformed instruction: {err}", cause=err.reason)
            return None
        return instruction if self.offer(instruction) else None

    def offer(self, instruction: Instruction) -> bool:
        """Judge one instruction now; True if accepted (a nil command only refreshes liveness)."""
        now_ns = self.clock.now_ns()
        self.sent.prune(now_ns)
        if instruction.vehicle != self.vehicle:
            return self._reject("wrong_vehicle", f"instruction for vehicle {instruction.vehicle!r}")
        seq, t_capture_ns = instruction.frame_seq, instruction.t_capture_ns
        if not self.sent.knows(seq, t_capture_ns):
            if self.sent.forgot(seq, t_capture_ns):
                return self._late(now_ns - t_capture_ns)
            return self._reject("unknown_frame", "instruction names a frame this car did not send")
        # Any answer to a frame we sent proves the advisor alive and frees its in-flight slot,
        # and those of the older frames still waiting (a server may drop superseded frames).
        self.sent.mark_answered(seq)
        self.last_answer_ns = now_ns
        odometer_m = self.answered_odometer_m = self.sent.odometer_at(seq, t_capture_ns)
        latency_ns = now_ns - t_capture_ns
        smoothed = self.answer_latency_ns
        self.answer_latency_ns = (
            latency_ns
            if smoothed is None
            else smoothed + LATENCY_SMOOTHING * (latency_ns - smoothed)
        )
        if self._held is not None and instruction.frame_seq <= self._held.frame_seq:
            return self._reject(
                "older_frame", "instruction answers a frame older than the one in use"
            )
        self.accepted += 1
        if instruction.command is not None:
            reach_m = self.reach_m if instruction.valid_for_m is None else instruction.valid_for_m
            then = None
            if instruction.then_command is not None and self.use_then:
                then_reach_m = instruction.then_valid_for_m
                then = Held(
                    instruction.then_command, seq, t_capture_ns, odometer_m,
                    reach_m + self.reach_m if then_reach_m is None else then_reach_m,
                )  # fmt: skip
            held = Held(instruction.command, seq, t_capture_ns, odometer_m, reach_m, then)
            if then is not None and self.agreement and self._outvoted(held):
                held = dataclasses.replace(held, outvoted=True)
            self._answers.append(held)
            if instruction.command is not Command.MIDDLE:
                self._side = held
        return True

    @property
    def _held(self) -> Held | None:
        """The instruction in use: the newest answer with a command."""
        return self._answers[-1] if self._answers else None

    def current(self, odometer_m: float = 0.0) -> Held | None:
        """The instruction in use at odometer reading `odometer_m` (its first command, or the
        next decision it named once the car drove past the first), or None when there is none,
        it is older than max age, or the car drove past where it holds; a next decision (and
        with `vote_first` any command) only as the held answers agree on it (`agreement`)."""
        now_ns = self.clock.now_ns()  # once: the vote judges every held answer's age by it
        newest = self._held
        held = self._usable(newest, odometer_m, now_ns)
        if held is None or not self.agreement or (held is newest and not self.vote_first):
            return held
        return self._agreed(odometer_m, now_ns)

    def _outvoted(self, answer: Held) -> bool:
        """Whether the first commands that held where `answer`'s frame was taken (of any age),
        its own among them, name another command more often than its own."""
        votes = collections.Counter(
            held.command for held in (*self._answers, answer) if held.left_m(answer.odometer_m) >= 0
        )
        return votes.most_common(1)[0][1] > votes[answer.command]

    def _agreed(self, odometer_m: float, now_ns: int) -> Held | None:
        """The newest part of the command most held answers name at `odometer_m`, if at least
        the `agreement` share of those holding one there name it and no other as many; the
        next decision of an outvoted answer does not vote."""
        recent = itertools.takewhile(
            lambda answer: answer.age_ns(now_ns) <= self.max_age_ns, reversed(self._answers)
        )
        parts = [
            part
            for answer in recent
            if (part := self._usable(answer, odometer_m, now_ns)) is not None
            and (part is answer or not answer.outvoted)
        ]
        if not parts:
            return None
        (command, votes), *others = collections.Counter(p.command for p in parts).most_common()
        if votes < self.agreement * len(parts) or (others and others[0][1] == votes):
            return None
        return next(part for part in parts if part.command is command)

    def side(self, odometer_m: float) -> Held | None:
        """The newest LEFT or RIGHT instruction, while still usable: the side a MIDDLE must not
        undo while the car still sees the obstacle (ControlLoop.step)."""
        side = self._usable(self._side, odometer_m, self.clock.now_ns())
        return None if side is None or side.command is Command.MIDDLE else side

    def _usable(self, held: Held | None, odometer_m: float, now_ns: int) -> Held | None:
        if held is None or held.age_ns(now_ns) > self.max_age_ns:
            return None
        if held.left_m(odometer_m) >= 0:
            return held
        then = held.then
        return then if then is not None and then.left_m(odometer_m) >= 0 else None

    def unanswered(self) -> int:
        """Frames sent and not answered yet; a frame older than max age no longer counts."""
        now_ns = self.clock.now_ns()
        self.sent.prune(now_ns)
        return self.sent.unanswered(now_ns, self.max_age_ns)

    def _late(self, age_ns: int) -> bool:
        return self._reject(
            "late",
            f"instruction came {age_ns / 1e9:.2f} s after its frame's capture, over the max age "
            f"{self.max_age_ns / 1e9:.2f} s",
        )

    def _reject(self, reason: str, message: str, cause: str = "") -> bool:
        self.rejected[reason] += 1
        key = f"{reason}:{cause}"
        if key not in self._logged_causes:  # once per cause: a flood must not flood the log
            self._logged_causes.add(key)
            log.warning("%s (reason %s; further ones are only counted)", message, reason)
        return False
