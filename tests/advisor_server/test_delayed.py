"""The load-test stand-in for a slow model: the backend's own answer, only later."""

from __future__ import annotations

import asyncio
import time

import numpy as np

from advisor_server.backends import AdviceRequest, make_backend
from advisor_server.backends.delayed import DelayedBackend
from advisor_server.config import ServerConfig
from shared import Command


def test_an_answer_delay_wraps_the_backend_and_answers_as_it_would_later() -> None:
    plain = make_backend(ServerConfig(backend="oracle", http=None))
    assert not isinstance(plain, DelayedBackend)
    backend = make_backend(ServerConfig(backend="oracle", http=None, answer_delay_s=0.2))
    assert isinstance(backend, DelayedBackend)
    assert (backend.name, backend.model) == ("oracle", "ground-truth+0.2s")
    request = AdviceRequest(b"", np.zeros((8, 8, 3), np.uint8), "", meta={"oracle": "LEFT"})

    async def ask() -> tuple[float, Command | None]:
        await backend.start()
        assert await backend.ready()
        started = time.monotonic()
        advice = await backend.advise(request)
        await backend.close()
        return time.monotonic() - started, advice.command

    took_s, command = asyncio.run(ask())
    assert command is Command.LEFT and took_s >= 0.2
