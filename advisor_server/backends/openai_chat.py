"""Any OpenAI-compatible chat-completions server: vLLM, SGLang, Ollama, llama.cpp, OpenAI.

The prompt text comes before the image in the user message so servers with prefix caching
reuse it. No SDK retries: the server's own `--timeout` is the whole budget for one frame.

A server that refuses the requested `--constrain` (HTTP 400 or 422, as `transformers serve`
does for vLLM's `structured_outputs`) is asked again without it; when that works, the backend
says so once, with the server's own reason, and carries on unconstrained (`constrain` is what
is in force). One that ignores `response_format` (`transformers serve` again) shows it by
answering text, not JSON: said once, and the constraint is dropped likewise.

The model server is checked at start and every HEALTH_EVERY_S after (`GET /models`, no
inference): while it cannot be reached, or does not list the model, `health` says why with
its URL, /readyz is false with that reason, and the log says so once per change.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import dataclasses
import logging
import os
from typing import Any

import openai

from advisor_server.backends.base import Advice, AdviceRequest, BackendError
from advisor_server.config import Constrain, OpenAIOptions
from advisor_server.parser import parse_answer
from shared import Command

log = logging.getLogger(__name__)

DIRECTIONS = [command.value for command in Command]
HEALTH_EVERY_S = 10.0
REFUSAL_STATUSES = (400, 422)  # how servers say "I do not know that field"
HEALTH_TIMEOUT_S = 2.0

ANSWER_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        "reasoning": {"type": "string"},
        "direction": {"type": "string", "enum": DIRECTIONS},
    },
    "required": ["reasoning", "direction"],
    "additionalProperties": False,
}


def build_request(options: OpenAIOptions, prompt: str, jpeg: bytes) -> dict[str, Any]:
    """The keyword arguments of `chat.completions.create` for one frame."""
    data_url = "data:image/jpeg;base64," + base64.b64encode(jpeg).decode("ascii")
    request: dict[str, Any] = {
        "model": options.model,
        "messages": [
            {
                "role": "user",
                "content": [
                    {"type": "text", "text": prompt},
                    {"type": "image_url", "image_url": {"url": data_url}},
                ],
            }
        ],
    }
    if options.token_field != "none":
        request[options.token_field] = options.max_tokens
    if options.temperature is not None:
        request["temperature"] = options.temperature
    if options.constrain == "json_schema":
        request["response_format"] = {
            "type": "json_schema",
            "json_schema": {"name": "driving_advice", "schema": ANSWER_SCHEMA, "strict": True},
        }
    elif options.constrain == "choice":
        request["extra_body"] = {"structured_outputs": {"choice": DIRECTIONS}}
    return request


class OpenAIBackend:
    name = "openai"

    def __init__(self, options: OpenAIOptions, timeout_s: float) -> None:
        self.options = options
        self.model = options.model
        self.url = options.base_url
        self.constrain = options.constrain  # in force: "none" once the server refused it
        self.health: str | None = "not checked yet"  # None: reachable, serving the model
        self._watch: asyncio.Task[None] | None = None
        self._client = openai.AsyncOpenAI(
            base_url=options.base_url,
            # vLLM, Ollama and llama.cpp accept any key; a placeholder keeps the SDK quiet.
            api_key=os.environ.get(options.api_key_env) or "not-needed",
            timeout=timeout_s,
            max_retries=0,
        )

    async def start(self) -> None:
        """Check the model server once, then keep checking; an unreachable one does not stop
        the start (it may come up later), it keeps /readyz false."""
        await self.check_health()
        self._watch = asyncio.create_task(self._watch_health(), name="openai-health")

    async def check_health(self) -> None:
        """Ask the model list once and note (and log, on a change) what was found."""
        health = await self._health()
        if health != self.health:
            if health is None:
                log.info("model server at %s reachable, serving %s", self.url, self.model)
            else:
                log.warning("%s", health)
        self.health = health

    async def _health(self) -> str | None:
        try:
            models = await self._client.models.list(timeout=HEALTH_TIMEOUT_S)
        except openai.APIStatusError as err:
            return f"the model server at {self.url} answers HTTP {err.status_code}: {_body(err)}"
        except openai.APIError as err:  # no connection, a timeout, a reply that is not JSON
            return f"cannot reach the model server at {self.url}: {err}"
        served = [model.id for model in models.data]
        if served and self.model not in served:
            return (
                f"the model server at {self.url} does not serve --model {self.model!r} "
                f"(it serves {', '.join(served[:5])})"
            )
        return None

    async def _watch_health(self) -> None:
        while True:
            await asyncio.sleep(HEALTH_EVERY_S)
            await self.check_health()

    async def advise(self, request: AdviceRequest) -> Advice:
        try:
            text = await self._complete(request, self.constrain)
        except openai.APIStatusError as err:
            if self.constrain == "none" or err.status_code not in REFUSAL_STATUSES:
                raise self._error(err) from None
            try:
                text = await self._complete(request, "none")
            except openai.APIError:  # not the constraint's fault: report the first error
                raise self._error(err) from None
            log.warning(
                "the model server at %s refused --constrain %s (HTTP %d: %s); asking without "
                "it from now on", self.url, self.constrain, err.status_code, _body(err),
            )  # fmt: skip
            self.constrain = "none"
        except openai.APIError as err:
            raise self._error(err) from None
        if self.constrain == "json_schema" and not _json_shaped(text):
            log.warning(
                "the model server at %s answered text, not the JSON that --constrain "
                "json_schema asks for: it ignores response_format; reading its answers "
                "unconstrained from now on", self.url,
            )  # fmt: skip
            self.constrain = "none"
        parsed = parse_answer(text)
        return Advice(parsed.command, text, reason=parsed.reason)

    async def _complete(self, request: AdviceRequest, constrain: Constrain) -> str:
        options = dataclasses.replace(self.options, constrain=constrain)
        reply = await self._client.chat.completions.create(
            **build_request(options, request.prompt, request.jpeg)
        )
        if not reply.choices:
            raise BackendError("bad_reply", "no choices in the reply")
        return reply.choices[0].message.content or ""

    def _error(self, err: openai.APIError) -> BackendError:
        """The BackendError for an SDK error, naming the URL and the server's own reason."""
        if isinstance(err, openai.APITimeoutError):
            return BackendError("timeout", f"{self.url} did not answer in time")
        if isinstance(err, openai.APIStatusError):
            return BackendError(f"http_{err.status_code}", f"{self.url}: {_body(err)}")
        if isinstance(err, openai.APIConnectionError):
            return BackendError("connection", f"{self.url}: {err}"[:300])
        return BackendError("bad_reply", f"{self.url}: {err}"[:300])

    async def ready(self) -> bool:
        """As last checked (at most HEALTH_EVERY_S ago): /readyz costs the model server
        nothing."""
        return self.health is None

    async def close(self) -> None:
        if self._watch is not None:
            self._watch.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._watch
        await self._client.close()


def _json_shaped(text: str) -> bool:
    """Whether an answer could be the constrained JSON: it opens an object (a reply cut short
    by --max-tokens still does), or it is empty (no text says nothing about the server)."""
    stripped = text.lstrip()
    return not stripped or stripped.startswith("{")


def _body(err: openai.APIStatusError) -> str:
    """The server's own reason: its error message, else the response body, cut short."""
    body = err.body
    if isinstance(body, dict):  # OpenAI's {"error": {"message"}}, FastAPI's {"detail"}
        inner = body.get("error", body)
        message = inner.get("message") if isinstance(inner, dict) else inner
        message = message if message is not None else body.get("detail")
        text = str(message if message is not None else body)
    else:
        text = err.response.text or str(err.message)
    return " ".join(text.split())[:300]
