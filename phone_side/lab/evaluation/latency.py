"""Advisor latency in simulation time, so results do not depend on how fast this machine is."""

from __future__ import annotations

import dataclasses
import random
import threading
import time

from shared import Command, Instruction


class LatencyGate:
    """Holds each advisor answer until simulation time reaches its frame's capture time plus
    `latency_s`. When the simulation gets there before the real answer has arrived, `release`
    waits for it (wall clock, at most `wait_timeout_s`, after which the frame counts as lost).

    `error_rate` flips a delivered command to one of the other two at random, to model an
    unreliable VLM. Answers with no command (nil) are never flipped.
    """

    def __init__(
        self,
        latency_s: float,
        *,
        error_rate: float = 0.0,
        seed: int = 0,
        wait_timeout_s: float = 30.0,
    ) -> None:
        if latency_s < 0:
            raise ValueError("latency_s must be >= 0")
        if not 0.0 <= error_rate <= 1.0:
            raise ValueError("error_rate must be in 0..1")
        self.latency_ns = round(latency_s * 1e9)
        self.error_rate = error_rate
        self.wait_timeout_s = wait_timeout_s
        self._rng = random.Random(seed)
        self._changed = threading.Condition()
        self._awaited: dict[tuple[int, int], Instruction | None] = {}  # frame -> answer so far
        self.delivered = 0
        self.flipped = 0
        self.lost = 0

    def sent(self, seq: int, t_capture_ns: int) -> None:
        """A frame went to the advisor; its answer is due at t_capture_ns + latency."""
        with self._changed:
            self._awaited[(seq, t_capture_ns)] = None

    def arrived(self, instruction: Instruction) -> None:
        """Hand-off from the receive path (any thread)."""
        key = (instruction.frame_seq, instruction.t_capture_ns)
        with self._changed:
            if key in self._awaited and self._awaited[key] is None:
                self._awaited[key] = instruction
                self._changed.notify_all()

    def release(self, now_ns: int) -> list[Instruction]:
        """Answers due at simulation time `now_ns`, oldest frame first; waits for late ones."""
        due: list[Instruction] = []
        with self._changed:
            for key in sorted(self._awaited):
                if key[1] + self.latency_ns > now_ns:
                    continue
                answer = self._await(key)
                del self._awaited[key]
                if answer is None:
                    self.lost += 1
                else:
                    due.append(self._maybe_flip(answer))
        self.delivered += len(due)
        return due

    def clear(self) -> None:
        """Forget every awaited frame (a new episode); their answers will be ignored."""
        with self._changed:
            self._awaited.clear()

    @property
    def pending(self) -> int:
        with self._changed:
            return len(self._awaited)

    def _await(self, key: tuple[int, int]) -> Instruction | None:
        deadline = time.monotonic() + self.wait_timeout_s
        while self._awaited[key] is None:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._changed.wait(remaining)
        return self._awaited[key]

    def _maybe_flip(self, answer: Instruction) -> Instruction:
        if answer.command is None or self._rng.random() >= self.error_rate:
            return answer
        self.flipped += 1
        wrong = self._rng.choice([c for c in Command if c is not answer.command])
        return dataclasses.replace(answer, command=wrong)
