"""A backend made as slow as a VLM: load tests of a real server (`--answer-delay`).

Each answer takes `delay_s` longer than the backend under it, and holds the server's
concurrency slot the whole time, as a model's 2-8 s would: what a car's frames then cost the
server (queueing, frames superseded) is measured, not modelled on the car's side. Only the
four calls of `Backend` pass through: a model server's health reasons do not (load tests run
the oracle or vision backend).
"""

from __future__ import annotations

import asyncio

from advisor_server.backends.base import Advice, AdviceRequest, Backend


class DelayedBackend:
    def __init__(self, inner: Backend, delay_s: float) -> None:
        if not delay_s > 0:
            raise ValueError("a delayed backend needs a delay above 0 s")
        self._inner = inner
        self.delay_s = delay_s
        self.name = inner.name
        self.model = f"{inner.model}+{delay_s:g}s"  # a stand-in: the answers say so

    async def start(self) -> None:
        await self._inner.start()

    async def advise(self, request: AdviceRequest) -> Advice:
        await asyncio.sleep(self.delay_s)
        return await self._inner.advise(request)

    async def ready(self) -> bool:
        return await self._inner.ready()

    async def close(self) -> None:
        await self._inner.close()
