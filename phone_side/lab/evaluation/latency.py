"""Advisor latency in simulation time, so results do not depend on how fast this machine is."""

from __future__ import annotations

import dataclasses
import math
import random
import threading
import time

from shared import Command, Instruction

Z90 = 1.2815515655446004  # the standard normal's 90th percentile
_DROPPED = object()  # an awaited frame the server dropped: a newer one was answered first


class LatencyGate:
    """Holds each advisor answer until simulation time reaches its frame's capture time plus
    its latency. When the simulation gets there before the real answer has arrived, `release`
    waits for it (wall clock, at most `wait_timeout_s`, after which the frame counts as lost).

    The latency: `latency_s` for every frame; with `latency_p90_s`, drawn per frame from a
    lognormal with median `latency_s` and that 90th percentile (VLM answer times have a long
    tail); with `measured`, the advisor's real wall time from send to answer, counted as
    simulation time (what this machine's model really costs). `paced` (measured, with the
    simulation held to the wall clock's pace by its driver) never waits: an unanswered frame
    is not due yet, so frames go on being sent while others are in flight, as on a car.

    `error_rate` flips a delivered command to one of the other two at random, to model an
    unreliable VLM. Answers with no command (nil) are never flipped. With `error_run_s` the
    misreadings come in runs, as a VLM misreads a scene the same way frame after frame: a
    two-state chain over capture time, wrong a share `error_rate` of the time in runs of
    `error_run_s` on average (exponential), each run wrong the same way (the true command
    turned by the same step).
    """

    def __init__(
        self,
        latency_s: float,
        *,
        latency_p90_s: float | None = None,
        measured: bool = False,
        paced: bool = False,
        error_rate: float = 0.0,
        error_run_s: float = 0.0,
        seed: int = 0,
        wait_timeout_s: float = 30.0,
    ) -> None:
        if latency_s < 0:
            raise ValueError("latency_s must be >= 0")
        if latency_p90_s is not None and not latency_p90_s > latency_s > 0:
            raise ValueError("a latency p90 needs 0 < latency < p90")
        if not 0.0 <= error_rate <= 1.0:
            raise ValueError("error_rate must be in 0..1")
        if error_run_s < 0:
            raise ValueError("error_run_s must be >= 0")
        self.latency_ns = round(latency_s * 1e9)
        self._sigma = math.log(latency_p90_s / latency_s) / Z90 if latency_p90_s else 0.0
        self.measured = measured or paced
        self.paced = paced
        self.error_rate = error_rate
        self.error_run_s = error_run_s
        self._chain_t_ns: int | None = None  # capture time the run chain last moved to
        self._misreading = 0  # 0: reading right; 1 or 2: the step a run turns commands by
        self.wait_timeout_s = wait_timeout_s
        self._rng = random.Random(seed)
        self._changed = threading.Condition()
        # frame -> its answer so far: None while awaited, or _DROPPED
        self._awaited: dict[tuple[int, int], Instruction | object | None] = {}
        # Per frame: its latency (drawn, or measured once answered), and its wall send time.
        self._latency_ns: dict[tuple[int, int], int] = {}
        self._sent_wall_ns: dict[tuple[int, int], int] = {}
        self.latencies_s: list[float] = []  # of every answer delivered, for the report
        self.delivered = 0
        self.flipped = 0
        self.lost = 0

    def sent(self, seq: int, t_capture_ns: int) -> None:
        """A frame went to the advisor; its answer is due at t_capture_ns + its latency."""
        key = (seq, t_capture_ns)
        with self._changed:
            self._awaited[key] = None
            self._sent_wall_ns[key] = time.monotonic_ns()
            if not self.measured:
                self._latency_ns[key] = self._draw_ns()

    def _draw_ns(self) -> int:
        if not self._sigma:
            return self.latency_ns
        return round(self.latency_ns * math.exp(self._sigma * self._rng.gauss(0.0, 1.0)))

    def arrived(self, instruction: Instruction) -> None:
        """Hand-off from the receive path (any thread). The older frames still unanswered were
        dropped by the server (a newer frame superseded them, docs/protocol.md), as the car's
        cache takes it too: the simulation does not wait for them."""
        key = (instruction.frame_seq, instruction.t_capture_ns)
        with self._changed:
            if key in self._awaited and self._awaited[key] is None:
                self._awaited[key] = instruction
                if self.measured:
                    self._latency_ns[key] = time.monotonic_ns() - self._sent_wall_ns[key]
                for older, answer in self._awaited.items():
                    if older[0] < key[0] and answer is None:
                        self._awaited[older] = _DROPPED
                self._changed.notify_all()

    def release(self, now_ns: int) -> list[Instruction]:
        """Answers due at simulation time `now_ns`, oldest frame first; waits for late ones."""
        due: list[Instruction] = []
        with self._changed:
            for key in sorted(self._awaited):
                so_far_ns = self._latency_so_far_ns(key)
                if key[1] + so_far_ns > now_ns:
                    continue
                if not self.paced:
                    answer = self._await(key)
                elif self._awaited[key] is not None:
                    answer = self._answer(key)
                elif so_far_ns < self.wait_timeout_s * 1e9:
                    continue  # in flight: the answer's real time is not over yet
                else:
                    answer = None
                if answer is not None and key[1] + self._latency_ns[key] > now_ns:
                    continue  # measured: its real time came out longer than now
                del self._awaited[key]
                latency_ns = self._latency_ns.pop(key, 0)
                self._sent_wall_ns.pop(key, None)
                if answer is None:  # never answered, or dropped
                    self.lost += 1
                else:
                    self.latencies_s.append(latency_ns / 1e9)
                    due.append(self._maybe_flip(answer))
        self.delivered += len(due)
        return due

    def _latency_so_far_ns(self, key: tuple[int, int]) -> int:
        """The frame's latency, or while a measured one is unanswered, the time it has taken."""
        known = self._latency_ns.get(key)
        if known is not None:
            return known
        return time.monotonic_ns() - self._sent_wall_ns[key]

    def clear(self, seed: int | None = None) -> None:
        """Forget every awaited frame (a new episode); their answers will be ignored. With
        `seed`, the episode's draws (latencies, misreadings) start from it, so an episode
        replays by its seed whatever episodes ran before it on this gate."""
        if seed is not None:
            self._rng = random.Random(seed)
        with self._changed:
            self._awaited.clear()
            self._latency_ns.clear()
            self._sent_wall_ns.clear()
        self._chain_t_ns, self._misreading = None, 0

    @property
    def pending(self) -> int:
        with self._changed:
            return len(self._awaited)

    def _await(self, key: tuple[int, int]) -> Instruction | None:
        """The frame's answer, waited for; None when it never came or was dropped."""
        deadline = time.monotonic() + self.wait_timeout_s
        while self._awaited[key] is None:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._changed.wait(remaining)
        return self._answer(key)

    def _answer(self, key: tuple[int, int]) -> Instruction | None:
        answer = self._awaited[key]
        return answer if isinstance(answer, Instruction) else None

    def _maybe_flip(self, answer: Instruction) -> Instruction:
        if answer.command is None:
            return answer
        commands = list(Command)
        if self.error_run_s > 0:
            step = self._run_step(answer.t_capture_ns)
            if not step:
                return answer
        elif self._rng.random() < self.error_rate:
            wrong = self._rng.choice([c for c in Command if c is not answer.command])
            step = commands.index(wrong) - commands.index(answer.command)
        else:
            return answer
        self.flipped += 1

        def turned(command: Command) -> Command:
            return commands[(commands.index(command) + step) % len(commands)]

        # a misread scene is misread whole: the next decision it names too
        then = None if answer.then_command is None else turned(answer.then_command)
        return dataclasses.replace(answer, command=turned(answer.command), then_command=then)

    def _run_step(self, t_capture_ns: int) -> int:
        """Move the run chain to `t_capture_ns`; the step of the misreading then, or 0."""
        p, run_s = self.error_rate, self.error_run_s
        if self._chain_t_ns is None:  # an episode's first answer: the chain's stationary odds
            self._misreading = self._rng.choice((1, 2)) if self._rng.random() < p else 0
        else:
            dt_s = max(0, t_capture_ns - self._chain_t_ns) / 1e9
            if self._misreading:
                if self._rng.random() >= math.exp(-dt_s / run_s):
                    self._misreading = 0
            elif p >= 1.0 or self._rng.random() >= math.exp(-dt_s * p / ((1.0 - p) * run_s)):
                self._misreading = self._rng.choice((1, 2))
        self._chain_t_ns = t_capture_ns
        return self._misreading
