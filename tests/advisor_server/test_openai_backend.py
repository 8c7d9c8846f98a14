"""The openai backend against a real HTTP server on loopback that checks every request the way
vLLM would (model name, message shape, prompt before image, a valid JPEG data URL) and
answers like vLLM/OpenAI: text, JSON, error statuses, slow replies."""

from __future__ import annotations

import asyncio
import base64
import json
import logging
import threading
import time
from collections.abc import Callable, Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import cv2
import httpx
import numpy as np
import pytest

from advisor_server import Advice, AdvisorServer, BackendError, OpenAIOptions
from advisor_server.backends import AdviceRequest, openai_chat
from advisor_server.backends.openai_chat import OpenAIBackend, build_request
from advisor_server.prompts import COT, load_prompt
from shared import Command
from tests.advisor_server.conftest import JPEG, Car, frame
from tests.conftest import Loopback

MODEL = "llava-hf/llava-1.5-7b-hf"
PROMPT = load_prompt("cot", "A toy car drives through a hallway that might have obstacles.")


class FakeVLLM:
    """reply(body) -> (status, json body, delay_s); records every validated request."""

    def __init__(self) -> None:
        self.requests: list[dict[str, Any]] = []
        self.problems: list[str] = []
        self.reply: Callable[[dict[str, Any]], tuple[int, dict[str, Any], float]] = lambda body: (
            200,
            completion("LEFT"),
            0.0,
        )
        fake = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:
                return None

            def do_GET(self) -> None:
                if self.path == "/v1/models":
                    self._send(200, {"object": "list", "data": [{"id": MODEL, "object": "model"}]})
                else:
                    self._send(404, {"error": {"message": "not found"}})

            def do_POST(self) -> None:
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                problem = check_request(body, self.path, self.headers.get("Authorization", ""))
                if problem:
                    fake.problems.append(problem)
                    self._send(400, {"error": {"message": problem, "type": "BadRequestError"}})
                    return
                fake.requests.append(body)
                status, reply, delay_s = fake.reply(body)
                time.sleep(delay_s)
                self._send(status, reply)

            def _send(self, status: int, payload: dict[str, Any]) -> None:
                data = json.dumps(payload).encode()
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (a timeout test)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.base_url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


def check_request(body: dict[str, Any], path: str, auth: str) -> str | None:
    if path != "/v1/chat/completions":
        return f"unexpected path {path}"
    if auth != "Bearer sk-test-key":
        return "missing API key"
    if body.get("model") != MODEL:
        return f"unknown model {body.get('model')!r}"
    messages = body.get("messages")
    if not (isinstance(messages, list) and len(messages) == 1 and messages[0]["role"] == "user"):
        return "expected one user message"
    content = messages[0]["content"]
    if [part["type"] for part in content] != ["text", "image_url"]:
        return "expected the prompt text, then the image"
    url = content[1]["image_url"]["url"]
    prefix = "data:image/jpeg;base64,"
    if not url.startswith(prefix):
        return "image is not a JPEG data URL"
    pixels = cv2.imdecode(np.frombuffer(base64.b64decode(url[len(prefix) :]), np.uint8), 1)
    if pixels is None:
        return "image does not decode"
    return None


def completion(text: str | None) -> dict[str, Any]:
    return {
        "id": "cmpl-1",
        "object": "chat.completion",
        "created": 0,
        "model": MODEL,
        "choices": [
            {
                "index": 0,
                "message": {"role": "assistant", "content": text},
                "finish_reason": "stop",
            }
        ],
        "usage": {"prompt_tokens": 10, "completion_tokens": 5, "total_tokens": 15},
    }


@pytest.fixture
def vllm(monkeypatch: pytest.MonkeyPatch) -> Iterator[FakeVLLM]:
    monkeypatch.setenv("TEST_VLLM_KEY", "sk-test-key")
    fake = FakeVLLM()
    yield fake
    fake.close()


def options(fake: FakeVLLM, **overrides: Any) -> OpenAIOptions:
    values: dict[str, Any] = {"base_url": fake.base_url, "model": MODEL}
    values.update({"api_key_env": "TEST_VLLM_KEY"}, **overrides)
    return OpenAIOptions(**values)


def request() -> AdviceRequest:
    return AdviceRequest(JPEG, np.zeros((32, 64, 3), np.uint8), PROMPT)


def ask(backend: OpenAIBackend) -> Any:
    async def run() -> Any:
        try:
            return await backend.advise(request())
        finally:
            await backend.close()

    return asyncio.run(run())


def test_request_shape_options() -> None:
    plain = build_request(OpenAIOptions(), "hi", JPEG)
    assert plain["max_tokens"] == 512 and "temperature" not in plain
    assert "response_format" not in plain and "extra_body" not in plain
    reasoning = build_request(
        OpenAIOptions(token_field="max_completion_tokens", max_tokens=64), "hi", JPEG
    )
    assert reasoning["max_completion_tokens"] == 64 and "max_tokens" not in reasoning
    bare = build_request(OpenAIOptions(token_field="none", temperature=0.0), "hi", JPEG)
    assert "max_tokens" not in bare and bare["temperature"] == 0.0


def test_free_text_answer_is_parsed(vllm: FakeVLLM) -> None:
    vllm.reply = lambda body: (200, completion("5. The car should drive on the **RIGHT** side."), 0)
    advice = ask(OpenAIBackend(options(vllm), timeout_s=5))
    assert advice.command is Command.RIGHT
    assert not vllm.problems
    (request,) = vllm.requests
    assert request["messages"][0]["content"][0]["text"] == PROMPT
    assert PROMPT.startswith(COT.splitlines()[0].replace("$context", "A toy car"))
    assert request["max_tokens"] == 512 and "temperature" not in request


def test_json_schema_constrained_answer(vllm: FakeVLLM) -> None:
    answer = json.dumps({"reasoning": "The cone blocks the right.", "direction": "LEFT"})
    vllm.reply = lambda body: (200, completion(answer), 0)
    advice = ask(OpenAIBackend(options(vllm, constrain="json_schema"), timeout_s=5))
    assert advice.command is Command.LEFT
    schema = vllm.requests[0]["response_format"]["json_schema"]["schema"]
    assert schema["properties"]["direction"]["enum"] == ["LEFT", "MIDDLE", "RIGHT"]
    assert schema["required"] == ["reasoning", "direction"]


def test_vllm_choice_and_reasoning_model_fields(vllm: FakeVLLM) -> None:
    vllm.reply = lambda body: (200, completion("MIDDLE"), 0)
    opts = options(vllm, constrain="choice", token_field="max_completion_tokens", max_tokens=16)
    advice = ask(OpenAIBackend(opts, timeout_s=5))
    assert advice.command is Command.MIDDLE
    (request,) = vllm.requests
    assert request["structured_outputs"] == {"choice": ["LEFT", "MIDDLE", "RIGHT"]}
    assert request["max_completion_tokens"] == 16 and "max_tokens" not in request


def test_a_refused_constraint_is_dropped_once_with_the_servers_reason(
    vllm: FakeVLLM, caplog: pytest.LogCaptureFixture
) -> None:
    """As `transformers serve` answers vLLM's structured_outputs: 422 with its reason."""

    def reply(body: dict[str, Any]) -> tuple[int, dict[str, Any], float]:
        if "structured_outputs" in body:
            reason = "Unexpected fields in the request: structured_outputs"
            return 422, {"error": {"message": reason}}, 0
        return 200, completion("Final answer: RIGHT"), 0

    vllm.reply = reply
    caplog.set_level(logging.WARNING, logger="advisor_server.backends.openai_chat")
    backend = OpenAIBackend(options(vllm, constrain="choice"), timeout_s=5)

    async def three() -> list[Advice]:
        try:
            return [await backend.advise(request()) for _ in range(3)]
        finally:
            await backend.close()

    answers = asyncio.run(three())
    assert [a.command for a in answers] == [Command.RIGHT] * 3  # never nil for ever
    assert backend.constrain == "none"
    # One refused try, then every request without the constraint.
    assert ["structured_outputs" in body for body in vllm.requests] == [True, False, False, False]
    (warning,) = [r.getMessage() for r in caplog.records]
    assert "refused --constrain choice (HTTP 422: Unexpected fields in the request" in warning
    assert vllm.base_url in warning


@pytest.mark.parametrize(
    ("text", "kept"),
    [('{"reasoning": "The cone on the right', True), ("", True), ("Final answer: LEFT", False)],
)
def test_json_schema_is_dropped_only_for_an_answer_that_is_not_json(
    vllm: FakeVLLM, text: str, kept: bool
) -> None:
    """A reply cut short by --max-tokens, or an empty one, says nothing about the server;
    plain text shows it ignored response_format."""
    vllm.reply = lambda body: (200, completion(text), 0)
    backend = OpenAIBackend(options(vllm, constrain="json_schema"), timeout_s=5)
    ask(backend)
    assert backend.constrain == ("json_schema" if kept else "none")


def test_an_error_that_is_not_the_constraints_keeps_it(vllm: FakeVLLM) -> None:
    vllm.reply = lambda body: (400, {"error": {"message": "image too large"}}, 0)
    backend = OpenAIBackend(options(vllm, constrain="json_schema"), timeout_s=5)
    with pytest.raises(BackendError, match="image too large"):
        ask(backend)
    assert backend.constrain == "json_schema"


@pytest.mark.parametrize("status", [400, 429, 500, 503])
def test_error_statuses_become_backend_errors(vllm: FakeVLLM, status: int) -> None:
    vllm.reply = lambda body: (status, {"error": {"message": "nope", "type": "x"}}, 0)
    with pytest.raises(BackendError) as caught:
        ask(OpenAIBackend(options(vllm), timeout_s=5))
    assert caught.value.reason == f"http_{status}"


def test_empty_content_gives_nil(vllm: FakeVLLM) -> None:
    vllm.reply = lambda body: (200, completion(None), 0)
    advice = ask(OpenAIBackend(options(vllm), timeout_s=5))
    assert (advice.command, advice.reason) == (None, "empty")


def test_slow_reply_times_out(vllm: FakeVLLM) -> None:
    vllm.reply = lambda body: (200, completion("LEFT"), 2.0)
    t0 = time.monotonic()
    with pytest.raises(BackendError) as caught:
        ask(OpenAIBackend(options(vllm), timeout_s=0.4))
    assert caught.value.reason == "timeout"
    assert time.monotonic() - t0 < 1.5


def test_readiness_follows_the_model_server(vllm: FakeVLLM) -> None:
    async def health(base_url: str, model: str = MODEL) -> tuple[bool, str | None]:
        backend = OpenAIBackend(OpenAIOptions(base_url=base_url, model=model), timeout_s=1)
        await backend.start()  # an unreachable server does not stop the start
        try:
            return await backend.ready(), backend.health
        finally:
            await backend.close()

    assert asyncio.run(health(vllm.base_url)) == (True, None)
    ready, why = asyncio.run(health("http://127.0.0.1:9/v1"))
    assert not ready and why is not None
    assert why.startswith("cannot reach the model server at http://127.0.0.1:9/v1")
    ready, why = asyncio.run(health(vllm.base_url, model="other-model"))
    assert not ready and why is not None and "does not serve --model 'other-model'" in why
    assert MODEL in why and vllm.base_url in why


def test_the_model_server_is_checked_again_and_errors_name_it(
    vllm: FakeVLLM, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    monkeypatch.setattr(openai_chat, "HEALTH_EVERY_S", 0.05)
    caplog.set_level(logging.INFO, logger="advisor_server.backends.openai_chat")
    url = vllm.base_url

    async def scenario() -> list[bool]:
        backend = OpenAIBackend(options(vllm), timeout_s=1)
        await backend.start()
        seen = [await backend.ready()]
        vllm.close()  # the model server goes away: the next checks find that out
        await asyncio.sleep(0.5)
        seen.append(await backend.ready())
        with pytest.raises(BackendError) as caught:
            await backend.advise(request())
        assert caught.value.reason == "connection" and url in str(caught.value)
        await backend.close()
        return seen

    assert asyncio.run(scenario()) == [True, False]
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert warnings == [f"cannot reach the model server at {url}: Connection error."]


def test_through_the_server_over_zenoh(vllm: FakeVLLM, loopback: Loopback, car: Car) -> None:
    from tests.advisor_server.conftest import server_config

    replies = iter([(200, completion("Final answer: RIGHT"), 0.0), (200, completion("x"), 3.0)])
    vllm.reply = lambda body: next(replies)
    config = server_config(loopback, backend="openai", timeout_s=0.5, openai=options(vllm))
    with AdvisorServer(config, session=loopback.server) as server:
        car.send(frame("car-1", 1))
        (answer,) = car.collect(1)
        assert (answer.command, answer.backend, answer.model) == (Command.RIGHT, "openai", MODEL)
        car.send(frame("car-1", 2))
        (late,) = car.collect(1)
        assert late.command is None and late.frame_seq == 2
        assert server.stats.backend_errors.get(reason="timeout") == 1


def test_readyz_names_the_unreachable_model_server(loopback: Loopback) -> None:
    from tests.advisor_server.conftest import server_config

    dead = OpenAIOptions(base_url="http://127.0.0.1:9/v1", model=MODEL)
    config = server_config(loopback, backend="openai", openai=dead, http=("127.0.0.1", 0))
    with AdvisorServer(config, session=loopback.server) as server:
        assert server.http_url is not None
        reply = httpx.get(server.http_url + "/readyz", timeout=5)
        status = server.status()
    assert reply.status_code == 503
    body = reply.json()
    assert body["ready"] is False and "http://127.0.0.1:9/v1" in body["reason"]
    assert status["backend"]["unready_reason"] == body["reason"]
    assert status["backend"]["constrain"] == "none"  # the constraint in force
