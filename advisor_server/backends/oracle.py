"""Simulation only: answers with the ground truth the simulator put in the frame's `meta`."""

from __future__ import annotations

from advisor_server.backends.base import Advice, AdviceRequest
from shared import Command

META_KEY = "oracle"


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
        return Advice(command, f"oracle: {command.value}", confidence=1.0)

    async def ready(self) -> bool:
        return True

    async def close(self) -> None:
        return None
