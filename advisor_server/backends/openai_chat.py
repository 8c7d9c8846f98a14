"""Any OpenAI-compatible chat-completions server: vLLM, SGLang, Ollama, llama.cpp, OpenAI.

The prompt text comes before the image in the user message so servers with prefix caching
reuse it. No SDK retries: the server's own `--timeout` is the whole budget for one frame.

The model server is checked at start and every HEALTH_EVERY_S after (`GET /models`, no
inference): while it cannot be reached, or does not list the model, `health` says why with
its URL, /readyz is false with that reason, and the log says so once per change.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import logging
import os
from typing import Any

import openai

from advisor_server.backends.base import Advice, AdviceRequest, BackendError
from advisor_server.config import OpenAIOptions
from advisor_server.parser import parse_answer
from shared import Command

log = logging.getLogger(__name__)

DIRECTIONS = [command.value for command in Command]
HEALTH_EVERY_S = 10.0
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
        kwargs = build_request(self.options, request.prompt, request.jpeg)
        try:
            reply = await self._client.chat.completions.create(**kwargs)
        except openai.APITimeoutError:
            raise BackendError("timeout", "the model server did not answer in time") from None
        except openai.APIStatusError as err:
            raise BackendError(f"http_{err.status_code}", f"{self.url}: {_body(err)}") from None
        except openai.APIConnectionError as err:
            raise BackendError("connection", f"{self.url}: {err}"[:300]) from None
        except openai.APIResponseValidationError as err:
            raise BackendError("bad_reply", str(err)[:200]) from None
        if not reply.choices:
            raise BackendError("bad_reply", "no choices in the reply")
        text = reply.choices[0].message.content or ""
        parsed = parse_answer(text)
        return Advice(parsed.command, text, reason=parsed.reason)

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


def _body(err: openai.APIStatusError) -> str:
    """The server's own reason: its error message, else the response body, cut short."""
    body = err.body
    if isinstance(body, dict):
        inner = body.get("error", body)
        message = inner.get("message") if isinstance(inner, dict) else inner
        text = str(message if message is not None else body)
    else:
        text = err.response.text or str(err.message)
    return " ".join(text.split())[:300]
