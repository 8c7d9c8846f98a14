"""The one backend interface: an image and a prompt in, answer text and a parsed command out.

Backends raise BackendError (with a short `reason` for counters) for failures they understand;
the server turns any failure or timeout into an Instruction whose command is nil.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import dataclasses
from collections.abc import Callable
from typing import Any, Protocol, TypeVar, runtime_checkable

import numpy as np

from shared import Command

T = TypeVar("T")


@dataclasses.dataclass(frozen=True, slots=True)
class AdviceRequest:
    """One frame to judge: the JPEG as sent, its decoded RGB pixels, the prompt, sim metadata."""

    jpeg: bytes
    rgb: np.ndarray  # (height, width, 3) uint8
    prompt: str
    meta: dict[str, Any] | None = None
    camera: dict[str, float] | None = None  # the frame's camera geometry, when the car sent it
    vehicle: str | None = None  # the car that sent it


@dataclasses.dataclass(frozen=True, slots=True)
class Advice:
    """A backend's answer. `command` None carries `reason` (refusal, ambiguous, no_oracle...)."""

    command: Command | None
    text: str
    reason: str | None = None
    confidence: float | None = None
    valid_for_m: float | None = None  # metres past the frame's capture the command holds
    then_command: Command | None = None  # the next decision's command, from valid_for_m on ...
    then_valid_for_m: float | None = None  # ... up to this far past the capture


class BackendError(Exception):
    """A failure the backend understood; `reason` is a short code such as `http_503`."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


class Backend(Protocol):
    name: str
    model: str

    async def start(self) -> None:
        """Load or connect; the server is ready only after this returns."""
        ...

    async def advise(self, request: AdviceRequest) -> Advice: ...

    async def ready(self) -> bool:
        """Whether the backend can answer now (for /readyz)."""
        ...

    async def close(self) -> None: ...


@runtime_checkable
class ReportsHealth(Protocol):
    """A backend that can say why it is not ready (one that talks to a model server)."""

    @property
    def health(self) -> str | None:
        """None when it can answer; else one line naming what is wrong and where."""
        ...


@runtime_checkable
class Constrained(Protocol):
    """A backend that constrains the model's answer, and may have had to stop doing so."""

    @property
    def constrain(self) -> str:
        """The constraint in force now ("none" where the model server refused it)."""
        ...


class WorkerThreads:
    """Runs blocking backend work on its own threads.

    A cancelled call (a timeout) keeps waiting for its thread before it ends, so the server's
    concurrency slot stays taken while the work really runs and no hidden queue builds up.
    """

    def __init__(self, workers: int, name: str) -> None:
        self._pool = concurrent.futures.ThreadPoolExecutor(workers, thread_name_prefix=name)

    async def run(self, fn: Callable[[], T]) -> T:
        work = asyncio.wrap_future(self._pool.submit(fn))
        try:
            return await asyncio.shield(work)
        except asyncio.CancelledError:
            await asyncio.wait({work})
            raise

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
