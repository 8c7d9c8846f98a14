"""The openai backend against an OpenAI-compatible server that others wrote and that runs on a
CPU: `transformers serve` hosting the tiny offline LLaVA the transformers tests build. What
the backend sends, image included, is what a real server accepts; a constraint the server
refuses (`choice`: HTTP 422) or ignores (`json_schema`: answered in plain text) is said once,
with the server's reason, and dropped, rather than answering nil for ever."""

from __future__ import annotations

import asyncio
import logging
import shutil
import subprocess
import time
from collections.abc import Iterator

import httpx
import numpy as np
import pytest

from advisor_server import Advice, OpenAIOptions
from advisor_server.backends import AdviceRequest
from advisor_server.backends.openai_chat import OpenAIBackend
from advisor_server.config import Constrain
from advisor_server.prompts import load_prompt
from shared import encode_jpeg
from tests.conftest import free_tcp_port

pytest.importorskip("transformers")
pytest.importorskip("torch")
TRANSFORMERS = shutil.which("transformers")
START_S = 180.0
IMAGE = np.random.default_rng(0).integers(0, 255, (160, 320, 3), dtype=np.uint8)
PROMPT = load_prompt("cot", "A toy car drives through a hallway that might have obstacles.")


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, str]]:
    """(base URL, model id) of `transformers serve` on 127.0.0.1, started once."""
    if TRANSFORMERS is None:
        pytest.skip("the transformers command is not installed")
    from tests.advisor_server.test_transformers_backend import build_tiny_llava

    model_dir = build_tiny_llava(tmp_path_factory.mktemp("served"))
    port = free_tcp_port()
    log = tmp_path_factory.mktemp("serve-log") / "serve.log"
    with log.open("w") as sink:
        process = subprocess.Popen(
            [TRANSFORMERS, "serve", str(model_dir), "--host", "127.0.0.1", "--port", str(port)],
            stdout=sink, stderr=subprocess.STDOUT,
        )  # fmt: skip
    base_url = f"http://127.0.0.1:{port}/v1"
    try:
        deadline = time.monotonic() + START_S
        while True:
            try:
                if httpx.get(f"{base_url}/models", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if process.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"transformers serve did not come up:\n{log.read_text()[-2000:]}")
            time.sleep(0.5)
        yield base_url, str(model_dir)
    finally:
        process.terminate()
        try:
            process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def advise(options: OpenAIOptions, times: int = 2) -> tuple[list[Advice], OpenAIBackend]:
    backend = OpenAIBackend(options, timeout_s=60)

    async def run() -> list[Advice]:
        await backend.start()
        try:
            jpeg = encode_jpeg(IMAGE, 80)
            return [await backend.advise(AdviceRequest(jpeg, IMAGE, PROMPT)) for _ in range(times)]
        finally:
            await backend.close()

    return asyncio.run(run()), backend


def test_a_frame_goes_through_a_real_server(served: tuple[str, str]) -> None:
    base_url, model = served
    (answer,), backend = advise(OpenAIOptions(base_url=base_url, model=model, max_tokens=8), 1)
    assert backend.health is None  # /models answered and lists the model
    assert answer.text  # the server ran the model on prompt and image; noise, so no command
    assert answer.command is None and answer.reason == "no_direction"


@pytest.mark.parametrize(
    ("constrain", "said"),
    [
        ("choice", "refused --constrain choice (HTTP 422: "),
        ("json_schema", "ignores response_format"),
    ],
)
def test_a_constraint_the_server_does_not_do_is_dropped_once(
    served: tuple[str, str], constrain: Constrain, said: str, caplog: pytest.LogCaptureFixture
) -> None:
    base_url, model = served
    caplog.set_level(logging.WARNING, logger="advisor_server.backends.openai_chat")
    options = OpenAIOptions(base_url=base_url, model=model, max_tokens=8, constrain=constrain)
    answers, backend = advise(options)
    assert backend.constrain == "none"
    assert all(answer.text for answer in answers)  # answered, not a nil error each time
    (warning,) = [record.getMessage() for record in caplog.records]
    assert said in warning and base_url in warning
    if constrain == "choice":
        assert "structured_outputs" in warning  # the server's own reason, from its body
