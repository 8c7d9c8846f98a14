"""The weight-free baseline: OpenCV free-space analysis (`advisor_server.freespace`).

The embedded default: no model, no GPU, about 2 ms a frame, and a fallback when the
model is down. Runs on worker threads (OpenCV releases the GIL).
"""

from __future__ import annotations

from advisor_server.backends.base import Advice, AdviceRequest, WorkerThreads
from advisor_server.freespace import Params, analyse


class VisionBackend:
    name = "vision"
    model = "freespace-v1"

    def __init__(self, workers: int = 2, params: Params | None = None) -> None:
        self._threads = WorkerThreads(workers, "vision")
        self._params = params or Params()

    async def start(self) -> None:
        return None

    async def advise(self, request: AdviceRequest) -> Advice:
        result = await self._threads.run(lambda: analyse(request.rgb, self._params))
        return Advice(result.command, result.explain(), result.reason, result.confidence)

    async def ready(self) -> bool:
        return True

    async def close(self) -> None:
        self._threads.close()
