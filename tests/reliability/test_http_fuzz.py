"""The HTTP API fuzzed from its own OpenAPI schema (schemathesis), and the JPEG decoding path
fuzzed with truncated and mutated JPEGs (hypothesis), directly and through POST /v1/advise.

No 5xx but the documented 503s (/readyz when the backend cannot answer, /v1/advise at the
concurrency limit), no crash. The app serves no schema itself (`openapi_url=None`): the test
builds it with FastAPI's `app.openapi()` and runs the cases against a served AdvisorServer
on 127.0.0.1. `/v1/events` is left out: it is an endless event stream by design.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import httpx
import numpy as np
import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from schemathesis.core.result import Ok

from advisor_server import AdvisorServer, ServerConfig
from advisor_server.http_app import create_app
from shared import InvalidImage, SessionConfig, decode_jpeg, encode_jpeg, open_session
from tests.conftest import free_tcp_port

JPEG = encode_jpeg(np.random.default_rng(0).integers(0, 255, (32, 64, 3), dtype=np.uint8), 85)
DOCUMENTED_503 = {"/readyz", "/v1/advise"}


@pytest.fixture(scope="module")
def http_server() -> Iterator[AdvisorServer]:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    session_config = SessionConfig(mode="peer", listen=(endpoint,))
    config = ServerConfig(backend="oracle", session=session_config, http=("127.0.0.1", 0))
    with open_session(session_config) as session, AdvisorServer(config, None, session) as server:
        yield server


def test_http_api_from_its_schema(http_server: AdvisorServer) -> None:
    """Every operation of the schema but /v1/events, 40 generated requests each (schemathesis
    strategies run by hypothesis; its pytest plugin does not load under this pytest)."""
    api = schemathesis.openapi.from_dict(create_app(http_server).openapi())
    statuses: dict[str, set[int]] = {}
    for result in api.get_all_operations():
        assert isinstance(result, Ok), result
        operation = result.ok()
        if operation.path == "/v1/events":
            continue
        label = f"{operation.method.upper()} {operation.path}"
        statuses[label] = set()

        @given(case=operation.as_strategy())
        @settings(
            max_examples=40, deadline=None, database=None, suppress_health_check=list(HealthCheck)
        )
        def call(case: schemathesis.Case[Any]) -> None:
            response = case.call(base_url=http_server.http_url, timeout=10)
            status = response.status_code
            statuses[f"{case.method.upper()} {case.path}"].add(status)
            assert status < 500 or (status == 503 and case.path in DOCUMENTED_503), (
                case.method,
                case.formatted_path,
                status,
                response.text[:200],
            )

        call()
    print("http fuzz statuses:", {k: sorted(v) for k, v in sorted(statuses.items())})
    assert len(statuses) >= 7


def _mutated_jpegs() -> st.SearchStrategy[bytes]:
    truncated = st.integers(0, len(JPEG)).map(lambda n: JPEG[:n])
    flipped = st.lists(
        st.tuples(st.integers(0, len(JPEG) - 1), st.integers(0, 255)), min_size=1, max_size=20
    ).map(_flip)
    spliced = st.tuples(st.integers(0, len(JPEG)), st.binary(max_size=200)).map(
        lambda cut: JPEG[: cut[0]] + cut[1] + JPEG[cut[0] :]
    )
    return st.one_of(truncated, flipped, spliced, st.binary(max_size=400))


def _flip(edits: list[tuple[int, int]]) -> bytes:
    data = bytearray(JPEG)
    for index, value in edits:
        data[index] = value
    return bytes(data)


@given(data=_mutated_jpegs(), size=st.sampled_from([None, (64, 32), (32, 64)]))
@settings(max_examples=600, deadline=None, suppress_health_check=list(HealthCheck))
def test_jpeg_decoding_never_fails_but_as_invalid_image(
    data: bytes, size: tuple[int, int] | None
) -> None:
    width, height = size if size is not None else (None, None)
    try:
        rgb = decode_jpeg(data, width, height)
    except InvalidImage as err:
        assert err.reason in ("bad_jpeg", "size_mismatch")
        return
    assert rgb.dtype == np.uint8 and rgb.ndim == 3 and rgb.shape[2] == 3
    if size is not None:
        assert rgb.shape[:2] == (height, width)


@given(data=_mutated_jpegs())
@settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
def test_advise_over_http_with_mutated_jpegs(http_server: AdvisorServer, data: bytes) -> None:
    response = httpx.post(
        f"{http_server.http_url}/v1/advise",
        content=data,
        headers={"Content-Type": "image/jpeg"},
        params={"vehicle": "fuzz", "seq": 1},
        timeout=10,
    )
    assert response.status_code in (200, 400), (response.status_code, response.text[:200])
    if response.status_code == 200:
        assert response.json()["vehicle"] == "fuzz"
