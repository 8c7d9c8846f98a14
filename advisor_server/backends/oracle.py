"""Simulation only: answers with the ground truth the simulator put in the frame's `meta`."""

from __future__ import annotations

import math

from advisor_server.backends.base import Advice, AdviceRequest
from shared import Command

META_KEY = "oracle"
SPAN_KEY = "oracle_valid_for_m"  # how far the car may drive before the answer changes


class OracleBackend:
    name = "oracle"
    model = "ground-truth"

    async def start(self) -> None:
        return None

    async def advise(self, request: AdviceRequest) -> Advice:
        value = (request.meta or {}).get(META_KEY)
        command = Command.from_word(value) if isinstance(value, str) else None
        if command is None or command.value != str(value).upper():
            return Advice(None, "the frame carries no oracle label", reason="no_oracle")
        span = (request.meta or {}).get(SPAN_KEY)
        valid_for_m = None
        if isinstance(span, (int, float)) and not isinstance(span, bool):
            valid_for_m = float(span) if 0 <= span < math.inf else None  # not NaN, nor infinite
        return Advice(command, f"oracle: {command.value}", confidence=1.0, valid_for_m=valid_for_m)

    async def ready(self) -> bool:
        return True

    async def close(self) -> None:
        return None
