"""Any OpenAI-compatible chat-completions server: vLLM, SGLang, Ollama, llama.cpp, OpenAI.

The prompt text comes before the image in the user message so servers with prefix caching
reuse it. No SDK retries: the server's own `--timeout` is the whole budget for one frame.
"""

from __future__ import annotations

import base64
import os
from typing import Any

import openai

from advisor_server.backends.base import Advice, AdviceRequest, BackendError
from advisor_server.config import OpenAIOptions
from advisor_server.parser import parse_answer
from shared import Command

DIRECTIONS = [command.value for command in Command]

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
        self._client = openai.AsyncOpenAI(
            base_url=options.base_url,
            # vLLM, Ollama and llama.cpp accept any key; a placeholder keeps the SDK quiet.
            api_key=os.environ.get(options.api_key_env) or "not-needed",
            timeout=timeout_s,
            max_retries=0,
        )

    async def start(self) -> None:
        return None

    async def advise(self, request: AdviceRequest) -> Advice:
        kwargs = build_request(self.options, request.prompt, request.jpeg)
        try:
            reply = await self._client.chat.completions.create(**kwargs)
        except openai.APITimeoutError:
            raise BackendError("timeout", "the model server did not answer in time") from None
        except openai.APIStatusError as err:
            raise BackendError(f"http_{err.status_code}", str(err.message)[:200]) from None
        except openai.APIConnectionError as err:
            raise BackendError("connection", str(err)[:200]) from None
        except openai.APIResponseValidationError as err:
            raise BackendError("bad_reply", str(err)[:200]) from None
        if not reply.choices:
            raise BackendError("bad_reply", "no choices in the reply")
        text = reply.choices[0].message.content or ""
        parsed = parse_answer(text)
        return Advice(parsed.command, text, reason=parsed.reason)

    async def ready(self) -> bool:
        """The server answers its model list (cheap, no inference)."""
        try:
            await self._client.models.list(timeout=2.0)
        except openai.APIError:
            return False
        return True

    async def close(self) -> None:
        await self._client.close()
