"""Simulation only: answers with the ground truth the simulator put in the frame's `meta`."""

from __future__ import annotations

import math

from advisor_server.backends.base import Advice, AdviceRequest
from shared import Command, next_decision_problem

META_KEY = "oracle"
SPAN_KEY = "oracle_valid_for_m"  # how far the car may drive before the answer changes
THEN_KEY = "oracle_then"  # the next decision, when the simulator says the camera sees it ...
THEN_SPAN_KEY = "oracle_then_valid_for_m"  # ... and how far past the capture it holds


class OracleBackend:
    name = "oracle"
    model = "ground-truth"

    async def start(self) -> None:
        return None

    async def advise(self, request: AdviceRequest) -> Advice:
        meta = request.meta or {}
        command = _command(meta.get(META_KEY))
        if command is None:
            return Advice(None, "the frame carries no oracle label", reason="no_oracle")
        valid_for_m = _metres(meta.get(SPAN_KEY))
        then_command = _command(meta.get(THEN_KEY))
        then_valid_for_m = _metres(meta.get(THEN_SPAN_KEY))
        if then_command is None or next_decision_problem(
            command, valid_for_m, then_command, then_valid_for_m
        ):
            then_command = then_valid_for_m = None  # a next decision that cannot follow this one
        text = f"oracle: {command.value}" + (f", then {then_command.value}" if then_command else "")
        return Advice(
            command, text, confidence=1.0, valid_for_m=valid_for_m,
            then_command=then_command, then_valid_for_m=then_valid_for_m,
        )  # fmt: skip

    async def ready(self) -> bool:
        return True

    async def close(self) -> None:
        return None


def _command(value: object) -> Command | None:
    """The command a meta value names exactly (LEFT, MIDDLE, RIGHT), else None."""
    if not isinstance(value, str):
        return None
    command = Command.from_word(value)
    return command if command is not None and command.value == value.upper() else None


def _metres(value: object) -> float | None:
    """A finite distance >= 0 from a meta value, else None (not NaN, nor infinite)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool) and 0 <= value < math.inf:
        return float(value)
    return None
