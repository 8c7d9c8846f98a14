"""The HTTP API on a real uvicorn inside the server: health, auth, metrics, status, advise,
frames, the event stream, and the dashboard in headless Chromium."""

from __future__ import annotations

import json
from collections.abc import Callable

import httpx
import pytest

from advisor_server import AdvisorServer
from shared import Command
from tests.advisor_server.chromium import CHROMIUM, Browser
from tests.advisor_server.conftest import JPEG, Car, FakeBackend, frame
from tests.conftest import wait_until

Start = Callable[..., AdvisorServer]
TOKEN = "s3cret-token"


def test_health_and_auth(start_server: Start) -> None:
    server = start_server(http=("127.0.0.1", 0), token=TOKEN)
    url = server.http_url
    assert httpx.get(f"{url}/healthz").json()["ok"] is True
    assert httpx.get(f"{url}/v1/status").status_code == 401
    assert httpx.get(f"{url}/", headers={"Authorization": "Bearer wrong-token"}).status_code == 401
    assert httpx.get(f"{url}/v1/events?token=nope").status_code == 401
    ok = httpx.get(f"{url}/v1/status", headers={"Authorization": f"Bearer {TOKEN}"})
    assert ok.status_code == 200 and ok.json()["server"] == "srv-test"
    assert httpx.get(f"{url}/v1/status?token={TOKEN}").status_code == 200
    assert server.stats.http_unauthorized.by_label("path") == {"v1": 2.0, "root": 1.0}
    assert "codriver_advisor_http_unauthorized_total" in httpx.get(f"{url}/metrics").text


def test_readiness_follows_the_backend(start_server: Start) -> None:
    backend = FakeBackend(is_ready=False)
    server = start_server(backend, http=("127.0.0.1", 0))
    assert httpx.get(f"{server.http_url}/readyz").status_code == 503
    backend.is_ready = True
    assert httpx.get(f"{server.http_url}/readyz").json() == {"ready": True, "backend": "fake"}


def test_metrics_and_status_after_traffic(start_server: Start, car: Car) -> None:
    server = start_server(http=("127.0.0.1", 0))
    for seq in range(1, 4):
        car.send(frame("car-1", seq, {"oracle": "RIGHT"}))
        car.collect(1)
    car.send_raw("car-1", b"garbage")
    assert wait_until(lambda: server.stats.frames_dropped.get(reason="not_msgpack") == 1)
    text = httpx.get(f"{server.http_url}/metrics").text
    assert 'codriver_advisor_frames_dropped_total{reason="not_msgpack"} 1' in text
    assert 'codriver_advisor_instructions_total{command="RIGHT"} 3' in text
    assert "codriver_advisor_frames_received_total 4" in text
    assert 'codriver_advisor_backend_latency_seconds_bucket{le="+Inf"} 3' in text
    assert "codriver_advisor_inflight 0" in text
    assert 'codriver_advisor_vehicle_last_seen_seconds{vehicle="car-1"}' in text
    status = httpx.get(f"{server.http_url}/v1/status").json()
    (vehicle,) = status["vehicles"]
    assert vehicle["vehicle"] == "car-1" and vehicle["frames_received"] == 4
    assert vehicle["instruction"]["command"] == "RIGHT" and vehicle["instruction"]["age_s"] >= 0
    assert status["backend"] == {"name": "oracle", "model": "ground-truth", "unready_reason": None}
    image = httpx.get(f"{server.http_url}/v1/vehicles/car-1/frame.jpg")
    assert image.headers["content-type"] == "image/jpeg" and image.content == JPEG
    assert httpx.get(f"{server.http_url}/v1/vehicles/nobody/frame.jpg").status_code == 404


def test_advise_over_http(start_server: Start) -> None:
    server = start_server(FakeBackend(), http=("127.0.0.1", 0))
    reply = httpx.post(
        f"{server.http_url}/v1/advise?vehicle=web-1&seq=5&t_capture_ns=77",
        content=JPEG,
        headers={"Content-Type": "image/jpeg"},
    )
    assert reply.status_code == 200
    body = reply.json()
    assert (body["vehicle"], body["frame_seq"], body["t_capture_ns"]) == ("web-1", 5, 77)
    assert body["command"] == Command.LEFT.value and body["backend"] == "fake"
    assert httpx.post(f"{server.http_url}/v1/advise", content=b"").status_code == 400
    assert httpx.post(f"{server.http_url}/v1/advise", content=b"\xff\xd8junk").status_code == 400
    assert httpx.post(f"{server.http_url}/v1/advise?vehicle=a/b", content=JPEG).status_code == 422


def test_event_stream_sends_updates(start_server: Start, car: Car) -> None:
    server = start_server(http=("127.0.0.1", 0))
    car.send(frame("car-7", 1, {"oracle": "LEFT"}))
    car.collect(1)
    with httpx.stream("GET", f"{server.http_url}/v1/events", timeout=5) as stream:
        lines = stream.iter_lines()
        assert next(lines) == "event: update"
        data = json.loads(next(lines).removeprefix("data: "))
    (view,) = data["vehicles"]
    assert view["vehicle"] == "car-7" and view["instruction"]["command"] == "LEFT"
    assert view["latency_ms"][0]["seq"] == 1


@pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium (apt-get install chromium)")
def test_dashboard_shows_frame_and_instruction(start_server: Start, car: Car) -> None:
    server = start_server(FakeBackend(), http=("127.0.0.1", 0), token=TOKEN)
    car.send(frame("car-dash", 1, {"answer": "RIGHT"}))
    car.collect(1)
    browser = Browser()
    try:
        browser.open(f"{server.http_url}/?token={TOKEN}")
        card = "document.querySelector('[data-vehicle=\"car-dash\"]')"
        assert browser.wait_for(f"{card} && {card}.querySelector('img').dataset.loaded === '1'")
        assert browser.evaluate(f"{card}.querySelector('.command').textContent") == "RIGHT"
        # Live: a new frame and answer show up without a reload.
        car.send(frame("car-dash", 2, {"answer": "LEFT"}))
        assert browser.wait_for(f"{card}.querySelector('.command').textContent === 'LEFT'")
        assert browser.evaluate("document.getElementById('link').dataset.state") == "open"
        dom = browser.evaluate("document.documentElement.outerHTML")
        browser.call("Page.enable")
        shot = browser.call("Page.captureScreenshot", format="png")["data"]
    finally:
        browser.close()
    assert "fake says LEFT" in dom and "frame 2" in dom
    assert len(shot) > 1000  # a rendered page, not an empty one


def test_the_first_event_comes_at_once_even_with_no_car(start_server: Start) -> None:
    server = start_server(http=("127.0.0.1", 0))
    with httpx.stream("GET", f"{server.http_url}/v1/events", timeout=5) as stream:
        lines = stream.iter_lines()
        assert next(lines) == "event: update"
        data = json.loads(next(lines).removeprefix("data: "))
    assert data["vehicles"] == [] and data["summary"]["backend"] == "oracle"


@pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium (apt-get install chromium)")
def test_dashboard_says_it_waits_for_cars_and_names_the_backend(
    start_server: Start, car: Car
) -> None:
    server = start_server(FakeBackend(), http=("127.0.0.1", 0))
    browser = Browser()
    try:
        browser.open(f"{server.http_url}/")
        waiting = "document.getElementById('waiting')"
        assert browser.wait_for(f"{waiting}.textContent.includes('fake / fake-1')")
        assert browser.evaluate(f"{waiting}.hidden") is False
        car.send(frame("car-late", 1, {"answer": "LEFT"}))
        assert browser.wait_for(f"{waiting}.hidden === true")
    finally:
        browser.close()
