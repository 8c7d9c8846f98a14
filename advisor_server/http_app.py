"""The HTTP face: health, readiness, metrics, status, advice without zenoh, a live dashboard.

Runs on the server's own event loop (uvicorn inside the process). The handlers see the server
only through `ServerView`: what they may read, and the two things they may do (ask for advice
on one image, count a refused request); they never reach into its parts. With a token set,
/v1/* and the dashboard need it, as an `Authorization: Bearer` header or, for the browser page
and its event stream (EventSource cannot send headers), a `token` query parameter. /healthz and
/metrics stay open.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import time
from collections.abc import AsyncIterator
from importlib import resources
from typing import Any, Protocol

from fastapi import FastAPI, HTTPException, Query, Request, Response
from fastapi.responses import HTMLResponse, JSONResponse, PlainTextResponse, StreamingResponse

from advisor_server.scheduler import AtCapacity
from shared import MAX_IMAGE_BYTES, Instruction, InvalidImage, is_valid_id

EVENT_PERIOD_S = 0.25  # the dashboard's update rate, whatever the frame rate
HEARTBEAT_S = 10.0


class ServerView(Protocol):
    """All the HTTP app knows of the server (AdvisorServer implements it)."""

    @property
    def server_id(self) -> str: ...
    @property
    def token(self) -> str | None: ...
    @property
    def stopping(self) -> bool: ...
    async def ready(self) -> bool: ...
    def unready_reason(self) -> str | None:
        """Why the backend cannot answer now, where it can say."""
        ...

    def status(self) -> dict[str, Any]:
        """The /v1/status document."""
        ...

    def summary(self) -> dict[str, Any]:
        """Backend, model, requests in flight and drops, for the dashboard."""
        ...

    def metrics_text(self) -> str:
        """Every metric in Prometheus' text format."""
        ...

    def frame_jpeg(self, vehicle: str) -> bytes | None: ...
    def vehicle_changes(self, since_version: int) -> tuple[int, list[dict[str, Any]]]:
        """The version now and the vehicles' views changed after `since_version`."""
        ...

    async def advise_image(
        self, jpeg: bytes, *, vehicle: str, seq: int, t_capture_ns: int, t_recv_ns: int
    ) -> Instruction:
        """Judge one image; raises AtCapacity, or InvalidImage for one that does not decode."""
        ...

    def refused(self, path: str) -> None:
        """Count a request refused for a bad token."""
        ...


def create_app(server: ServerView) -> FastAPI:
    app = FastAPI(title="codriver advisor", docs_url=None, redoc_url=None, openapi_url=None)
    token = server.token

    def authorize(request: Request) -> None:
        if token is None:
            return
        header = request.headers.get("authorization", "")
        given = header[7:] if header.lower().startswith("bearer ") else ""
        given = given or request.query_params.get("token", "")
        if not hmac.compare_digest(given.encode(), token.encode()):
            server.refused(request.url.path.split("/")[1] or "root")
            raise HTTPException(401, "a valid bearer token is required")

    @app.get("/healthz")
    async def healthz() -> dict[str, Any]:
        return {"ok": True, "server": server.server_id}

    @app.get("/readyz")
    async def readyz() -> JSONResponse:
        ready = await server.ready()
        body: dict[str, Any] = {"ready": ready, "backend": server.summary()["backend"]}
        if not ready:
            body["reason"] = server.unready_reason() or "the backend is not ready"
        return JSONResponse(body, 200 if ready else 503)

    @app.get("/metrics")
    async def metrics() -> PlainTextResponse:
        return PlainTextResponse(
            server.metrics_text(), media_type="text/plain; version=0.0.4; charset=utf-8"
        )

    @app.get("/v1/status")
    async def status(request: Request) -> dict[str, Any]:
        authorize(request)
        return server.status()

    @app.post("/v1/advise")
    async def advise(
        request: Request,
        vehicle: str = Query("http"),
        seq: int = Query(0, ge=0, le=2**63 - 1),
        t_capture_ns: int = Query(0, ge=0, le=2**63 - 1),
    ) -> dict[str, Any]:
        """Body: one JPEG (Content-Type image/jpeg). Returns the Instruction as JSON."""
        authorize(request)
        t_recv_ns = time.monotonic_ns()
        if not is_valid_id(vehicle):
            raise HTTPException(422, "vehicle must be 1-64 characters of [A-Za-z0-9_-]")
        body = await request.body()
        if not body:
            raise HTTPException(400, "the body must be a JPEG image")
        if len(body) > MAX_IMAGE_BYTES:
            raise HTTPException(413, f"the image is over {MAX_IMAGE_BYTES} bytes")
        try:
            instruction = await server.advise_image(
                body, vehicle=vehicle, seq=seq, t_capture_ns=t_capture_ns, t_recv_ns=t_recv_ns
            )
        except AtCapacity:
            raise HTTPException(
                503, "the advisor is at its concurrency limit", {"Retry-After": "1"}
            ) from None
        except InvalidImage as err:
            raise HTTPException(400, str(err)) from None
        return instruction.to_map()

    @app.get("/v1/vehicles/{vehicle}/frame.jpg")
    async def frame(request: Request, vehicle: str) -> Response:
        authorize(request)
        jpeg = server.frame_jpeg(vehicle)
        if jpeg is None:
            raise HTTPException(404, "no frame from that vehicle")
        return Response(jpeg, media_type="image/jpeg", headers={"Cache-Control": "no-store"})

    @app.get("/v1/events")
    async def events(request: Request) -> StreamingResponse:
        authorize(request)
        return StreamingResponse(
            _event_stream(server, request),
            media_type="text/event-stream",
            headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"},
        )

    @app.get("/")
    async def dashboard(request: Request) -> HTMLResponse:
        authorize(request)
        return HTMLResponse(_static("dashboard.html"))

    @app.get("/dashboard.js")
    async def dashboard_js() -> Response:
        return Response(_static("dashboard.js"), media_type="text/javascript")

    return app


def _static(name: str) -> str:
    return resources.files("advisor_server").joinpath("static", name).read_text("utf-8")


async def _event_stream(server: ServerView, request: Request) -> AsyncIterator[str]:
    """Server-sent events: the vehicles that changed, at most every EVENT_PERIOD_S; the first
    event comes at once, cars or none, so a page shows the backend before any car appears."""
    seen_version = -1
    last_sent = time.monotonic()
    while not server.stopping and not await request.is_disconnected():
        version, changed = server.vehicle_changes(seen_version)
        if version != seen_version:
            seen_version = version
            payload = {"vehicles": changed, "summary": server.summary()}
            yield f"event: update\ndata: {json.dumps(payload, default=_jsonable)}\n\n"
            last_sent = time.monotonic()
        elif time.monotonic() - last_sent > HEARTBEAT_S:
            yield ": heartbeat\n\n"
            last_sent = time.monotonic()
        await asyncio.sleep(EVENT_PERIOD_S)


def _jsonable(value: object) -> object:
    if isinstance(value, bytes):
        return None  # images go through /frame.jpg, never inside an event
    raise TypeError(f"cannot send {type(value).__name__} to the dashboard")
