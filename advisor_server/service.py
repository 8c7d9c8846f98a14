"""AdvisorServer: frames in over zenoh, a backend judges them, instructions out; HTTP beside.

Everything but zenoh's callbacks runs on one asyncio loop in a thread of its own, so the
server works the same as a library (tests, the bench) and under the CLI. The loop's shape is
openpilot's: the intake hands frames off, `_judge` computes, `_publish` writes.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from advisor_server.backends import Advice, AdviceRequest, Backend, BackendError, make_backend
from advisor_server.backends.base import Constrained, ReportsHealth, WorkerThreads
from advisor_server.config import ServerConfig
from advisor_server.fleet import Fleet
from advisor_server.intake import LatestSlots, OncePerInterval, RawFrame, frame_callback
from advisor_server.metrics import Gauge, Labels, render
from advisor_server.prompts import load_prompt
from advisor_server.scheduler import AtCapacity, Scheduler
from advisor_server.stats import ServerStats
from advisor_server.vehicles import Vehicles
from shared import (
    MAX_REASONING_CHARS,
    Command,
    Frame,
    Instruction,
    InvalidImage,
    ProtocolError,
    decode_as,
    decode_jpeg,
    encode,
    next_decision_problem,
    open_session,
    undeclare,
)

log = logging.getLogger(__name__)

START_TIMEOUT_S = 600.0  # a local model may take minutes to load
STOP_GRACE_S = 2.0
HOUSEKEEPING_S = 5.0


class AdvisorServer:
    """The advisor service. `with AdvisorServer(config) as server: ...` or start()/stop().

    `backend` overrides the one the config names (tests and the bench inject fakes);
    `session` reuses an open zenoh session instead of opening one from `config.session` (the
    caller then closes it).
    """

    def __init__(
        self,
        config: ServerConfig,
        backend: Backend | None = None,
        session: zenoh.Session | None = None,
    ) -> None:
        self.config = config
        self.prompt = load_prompt(config.prompt, config.context)
        self.backend = backend if backend is not None else make_backend(config)
        self.stats = ServerStats()
        self.vehicles = Vehicles()
        self.keys = config.keys
        self.t_start_ns = time.monotonic_ns()
        self._given_session = session
        self._session_cm: contextlib.AbstractContextManager[zenoh.Session] | None = None
        self._session: zenoh.Session | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._started = threading.Event()
        self._start_error: BaseException | None = None
        self._stop: asyncio.Event | None = None
        self._warn = OncePerInterval()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._decoders = WorkerThreads(max(1, min(config.max_concurrency, 4)), "jpeg")
        self.slots = LatestSlots(self._wake_from_zenoh, config.max_vehicles)
        self.fleet = Fleet(self.keys, config.server_id)
        self.scheduler = Scheduler(
            self.slots,
            self._judge_frame,
            max_inflight=config.max_inflight,
            max_concurrency=config.max_concurrency,
        )
        self.http_address: tuple[str, int] | None = None
        self._http: Any = None  # uvicorn.Server, imported only when HTTP is on

    # ---- lifetime ---------------------------------------------------------------------------

    def __enter__(self) -> AdvisorServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        """Open zenoh, start the backend and HTTP; returns when the server answers frames."""
        if self._given_session is None:
            self._session_cm = open_session(self.config.session)
            self._session = self._session_cm.__enter__()
        else:
            self._session = self._given_session
        self._thread = threading.Thread(target=self._run_loop, name="advisor-loop", daemon=True)
        self._thread.start()
        if not self._started.wait(START_TIMEOUT_S):
            self._start_error = TimeoutError(f"server not ready after {START_TIMEOUT_S:g} s")
        if self._start_error is not None:
            self.stop()
            raise self._start_error

    def stop(self) -> None:
        """Stop taking frames, finish or cancel running jobs, close everything. Idempotent."""
        loop, stop = self._loop, self._stop
        if loop is not None and stop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):  # the loop ended on its own meanwhile
                loop.call_soon_threadsafe(stop.set)
        if self._thread is not None:
            self._thread.join(timeout=STOP_GRACE_S + 10.0)
            self._thread = None
        if self._session_cm is not None:
            self._session_cm.__exit__(None, None, None)
            self._session_cm = None
        self._session = None

    @property
    def stopping(self) -> bool:
        return self._stop is not None and self._stop.is_set()

    @property
    def http_url(self) -> str | None:
        if self.http_address is None:
            return None
        host, port = self.http_address
        return f"http://{host}:{port}"

    # ---- the loop ---------------------------------------------------------------------------

    def _run_loop(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as err:  # report start-up failures to start()'s caller
            if not self._started.is_set():
                self._start_error = err
                self._started.set()
            else:
                log.exception("advisor loop ended with an error")

    async def _main(self) -> None:
        assert self._session is not None
        session = self._session
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        async with contextlib.AsyncExitStack() as cleanup:
            cleanup.callback(self._decoders.close)
            await self.backend.start()
            cleanup.push_async_callback(self.backend.close)
            cleanup.callback(self._undeclare_publishers)
            if self.config.http is not None:
                http_task = await self._start_http()
                cleanup.push_async_callback(self._stop_http, http_task)
            cleanup.push_async_callback(self.scheduler.close, STOP_GRACE_S)
            # Watch the other replicas before taking frames, answer before announcing: a
            # replica coming back answers its cars before the others hand them over (a few
            # frames answered twice, never a gap).
            watcher = self.fleet.watch(session)
            cleanup.callback(watcher.undeclare)
            callback = frame_callback(
                self.keys, self.slots, self.stats.frames_received.inc, self._dropped,
                self.fleet.owns,
            )  # fmt: skip
            subscriber = session.declare_subscriber(self.keys.all_of("frame"), callback)
            cleanup.callback(subscriber.undeclare)
            token = session.liveliness().declare_token(
                self.keys.advisor_token(self.config.server_id)
            )
            cleanup.callback(token.undeclare)
            housekeeping = asyncio.create_task(self._housekeeping())
            cleanup.callback(housekeeping.cancel)
            self._started.set()
            await self._stop.wait()

    async def _stop_http(self, task: asyncio.Task[None]) -> None:
        self._http.should_exit = True
        await asyncio.wait({task}, timeout=STOP_GRACE_S + 1.0)

    def _undeclare_publishers(self) -> None:
        for publisher in self._publishers.values():
            undeclare(publisher)
        self._publishers.clear()

    async def _start_http(self) -> asyncio.Task[None]:
        import uvicorn

        from advisor_server.http_app import create_app

        assert self.config.http is not None
        host, port = self.config.http
        uv_config = uvicorn.Config(
            create_app(self),
            host=host,
            port=port,
            log_level="warning",
            access_log=False,
            timeout_graceful_shutdown=1,
            lifespan="off",
        )
        self._http = uvicorn.Server(uv_config)
        task = asyncio.create_task(self._http.serve())
        while not self._http.started:
            if task.done():  # uvicorn logs why (port in use, ...) and exits
                raise OSError(f"cannot serve HTTP on {host}:{port}")
            await asyncio.sleep(0.01)
        sockname = self._http.servers[0].sockets[0].getsockname()
        self.http_address = (host, int(sockname[1]))
        return task

    async def _housekeeping(self) -> None:
        """Forget vehicles silent for `vehicle_idle_s`, so their state does not pile up."""
        while True:
            await asyncio.sleep(HOUSEKEEPING_S)
            cutoff = time.monotonic_ns() - int(self.config.vehicle_idle_s * 1e9)
            idle = self.slots.forget_idle(cutoff)
            self.vehicles.forget(idle)
            self.scheduler.forget(idle)
            for vehicle in idle:
                publisher = self._publishers.pop(vehicle, None)
                if publisher is not None:
                    undeclare(publisher)

    # ---- intake -----------------------------------------------------------------------------

    def _wake_from_zenoh(self) -> None:
        """On a zenoh thread: ask the loop to look at the slots (once per batch of frames)."""
        loop = self._loop
        if loop is not None:
            with contextlib.suppress(RuntimeError):  # loop closing: the frame is moot
                loop.call_soon_threadsafe(self.scheduler.wake)

    def _dropped(self, reason: str, detail: str) -> None:
        """A frame not answered; any thread. Superseded and another replica's car are normal,
        the rest is logged."""
        self.stats.frames_dropped.inc(reason=reason)
        if reason not in ("superseded", "not_owner"):  # both normal, both counted
            self._warn.warn(reason, f"dropped a frame ({reason}): {detail}")

    # ---- judging one frame ------------------------------------------------------------------

    async def _judge_frame(self, raw: RawFrame, own_wait_ns: int) -> None:
        try:
            frame = decode_as(raw.payload, Frame)
        except ProtocolError as err:
            self._dropped(err.reason, f"from {raw.vehicle}: {err}")
            return
        if frame.vehicle != raw.vehicle:
            self._dropped("vehicle_mismatch", f"{frame.vehicle!r} on {raw.vehicle!r}'s key")
            return
        try:
            rgb = await self._decoders.run(
                lambda: decode_jpeg(frame.image, frame.width, frame.height)
            )
        except InvalidImage as err:
            self._dropped(err.reason, f"from {raw.vehicle} seq {frame.seq}: {err}")
            return
        self.vehicles.frame_seen(frame)
        request = AdviceRequest(
            frame.image, rgb, self.prompt, frame.meta, frame.camera, frame.vehicle
        )
        t_model_ns = time.monotonic_ns()

        def answer(advice: Advice) -> None:
            model_ns = time.monotonic_ns() - t_model_ns
            instruction = self._instruction(
                frame.vehicle, frame.seq, frame.t_capture_ns, raw, advice
            )
            self._publish(instruction)
            self.vehicles.answered(instruction, model_ns / 1e6)
            self.stats.record_timing(
                instruction.t_server_done_ns - raw.t_recv_ns, model_ns, own_wait_ns
            )

        await self._advise(request, answer)

    async def _advise(self, request: AdviceRequest, answer: Callable[[Advice], None]) -> None:
        """Hand the backend's answer to `answer` as soon as there is one (after the timeout,
        a counted nil answer); return once the backend's work has really stopped, so the
        caller's global slot stays taken until then."""
        task = asyncio.create_task(self.backend.advise(request))
        done, _ = await asyncio.wait({task}, timeout=self.config.timeout_s)
        if task in done:
            answer(self._advice_of(task))
            return
        self.stats.backend_errors.inc(reason="timeout")
        answer(Advice(None, f"no answer within {self.config.timeout_s:g} s", "timeout"))
        task.cancel()
        await asyncio.wait({task})

    def _advice_of(self, task: asyncio.Task[Advice]) -> Advice:
        try:
            advice = task.result()
        except BackendError as err:
            self.stats.backend_errors.inc(reason=err.reason)
            self._warn.warn(f"backend:{err.reason}", f"backend error: {err}")
            return Advice(None, f"backend error: {err}", err.reason)
        except Exception as err:
            # The one broad catch: a backend bug (CUDA out of memory, a library's own error
            # type) must cost one answer, not the server. Counted under its type's name.
            reason = "exception_" + type(err).__name__
            self.stats.backend_errors.inc(reason=reason)
            self._warn.warn(reason, f"backend raised {type(err).__name__}: {err}")
            return Advice(None, f"backend error: {type(err).__name__}", reason)
        problem = _invalid_advice(advice)
        if problem is not None:  # a backend bug: one nil answer, counted, never a crash
            self.stats.backend_errors.inc(reason="bad_advice")
            self._warn.warn("bad_advice", f"backend gave an invalid answer: {problem}")
            return Advice(None, f"backend gave an invalid answer: {problem}", "bad_advice")
        return advice

    def _instruction(
        self, vehicle: str, seq: int, t_capture_ns: int, raw: RawFrame | None, advice: Advice
    ) -> Instruction:
        t_done_ns = time.monotonic_ns()
        reasoning = advice.text
        if advice.command is None:
            reasoning = f"[no command: {advice.reason}] {advice.text}".rstrip()
            self.stats.no_command.inc(reason=advice.reason or "unknown")
        self.stats.instructions.inc(command=advice.command.value if advice.command else "none")
        return Instruction(
            vehicle=vehicle,
            frame_seq=seq,
            t_capture_ns=t_capture_ns,
            command=advice.command,
            confidence=advice.confidence,
            backend=self.backend.name,
            model=self.backend.model,
            server=self.config.server_id,
            t_server_recv_ns=raw.t_recv_ns if raw is not None else t_done_ns,
            t_server_done_ns=t_done_ns,
            reasoning=_bounded(reasoning),
            valid_for_m=advice.valid_for_m,
            then_command=advice.then_command,
            then_valid_for_m=advice.then_valid_for_m,
        )

    def _publish(self, instruction: Instruction) -> None:
        assert self._session is not None
        publisher = self._publishers.get(instruction.vehicle)
        if publisher is None:
            publisher = self._session.declare_publisher(self.keys.instruction(instruction.vehicle))
            self._publishers[instruction.vehicle] = publisher
        publisher.put(encode(instruction))

    # ---- what the HTTP app sees (http_app.ServerView) -------------------------------------

    @property
    def server_id(self) -> str:
        return self.config.server_id

    @property
    def token(self) -> str | None:
        return self.config.token

    async def ready(self) -> bool:
        return await self.backend.ready()

    def unready_reason(self) -> str | None:
        """Why the backend cannot answer, where it can say (a model server's URL and error)."""
        return self.backend.health if isinstance(self.backend, ReportsHealth) else None

    async def advise_image(
        self, jpeg: bytes, *, vehicle: str, seq: int, t_capture_ns: int, t_recv_ns: int
    ) -> Instruction:
        """Judge one image outside zenoh (POST /v1/advise), in a global slot of its own."""
        if not self.scheduler.try_acquire():
            raise AtCapacity()
        try:
            try:
                rgb = await self._decoders.run(lambda: decode_jpeg(jpeg))
            except InvalidImage as err:
                self.stats.frames_dropped.inc(reason=err.reason)
                raise
            answers: list[Advice] = []
            await self._advise(AdviceRequest(jpeg, rgb, self.prompt), answers.append)
        finally:
            self.scheduler.release()
        raw = RawFrame(vehicle, b"", t_recv_ns)
        return self._instruction(vehicle, seq, t_capture_ns, raw, answers[0])

    def refused(self, path: str) -> None:
        self.stats.http_unauthorized.inc(path=path)

    def frame_jpeg(self, vehicle: str) -> bytes | None:
        return self.vehicles.frame_jpeg(vehicle)

    def vehicle_changes(self, since_version: int) -> tuple[int, list[dict[str, Any]]]:
        version = self.vehicles.version
        if version == since_version:
            return version, []
        return version, self.vehicles.describe(time.monotonic_ns(), since_version)

    def summary(self) -> dict[str, Any]:
        return {
            "server": self.config.server_id,
            "live_advisors": self.fleet.live,
            "backend": self.backend.name,
            "model": self.backend.model,
            "inflight": self.scheduler.active,
            "dropped": self.stats.frames_dropped.by_label("reason"),
        }

    def metrics_text(self) -> str:
        return render([*self.stats.metrics(), *self._gauges()])

    def _gauges(self) -> list[Gauge]:
        def inflight() -> list[tuple[Labels, float]]:
            return [((), float(self.scheduler.active))]

        def pending() -> list[tuple[Labels, float]]:
            return [((), float(self.slots.pending()))]

        def last_seen() -> list[tuple[Labels, float]]:
            now_ns = time.monotonic_ns()
            return [
                ((("vehicle", vehicle),), (now_ns - counts.last_recv_ns) / 1e9)
                for vehicle, counts in sorted(self.slots.counts().items())
            ]

        return [
            Gauge("codriver_advisor_inflight", "Backend requests running now.", inflight),
            Gauge("codriver_advisor_pending_frames", "Vehicles with a frame waiting.", pending),
            Gauge(
                "codriver_advisor_vehicle_last_seen_seconds",
                "Seconds since each vehicle's last frame.",
                last_seen,
            ),
        ]

    def status(self) -> dict[str, Any]:
        """The /v1/status document."""
        now_ns = time.monotonic_ns()
        counts = self.slots.counts()
        vehicles = self.vehicles.describe(now_ns)
        for view in vehicles:
            count = counts.get(view["vehicle"])
            view["frames_received"] = count.received if count else 0
            view["frames_superseded"] = count.superseded if count else 0
            view["last_seen_age_s"] = (
                round((now_ns - count.last_recv_ns) / 1e9, 3) if count else None
            )
            view["inflight"] = self.scheduler.inflight(view["vehicle"])
            del view["latency_ms"]
        return {
            "server": self.config.server_id,
            "backend": {
                "name": self.backend.name,
                "model": self.backend.model,
                "unready_reason": self.unready_reason(),
                **(
                    {"constrain": self.backend.constrain}
                    if isinstance(self.backend, Constrained)
                    else {}
                ),
            },
            "uptime_s": round((now_ns - self.t_start_ns) / 1e9, 3),
            "inflight": self.scheduler.active,
            "pending_frames": self.slots.pending(),
            "frames_dropped": self.stats.frames_dropped.by_label("reason"),
            "instructions": self.stats.instructions.by_label("command"),
            "fleet": {
                "live": self.fleet.live,
                "owned": [v["vehicle"] for v in vehicles if self.fleet.owns(v["vehicle"])],
            },
            "vehicles": vehicles,
        }


def _invalid_advice(advice: object) -> str | None:
    """What is wrong with a backend's answer, or None when it can become an Instruction."""
    if not isinstance(advice, Advice):
        return f"not an Advice but {type(advice).__name__}"
    if advice.command is not None and not isinstance(advice.command, Command):
        return f"command {advice.command!r:.40} is not a Command"
    if not isinstance(advice.text, str):
        return f"text is {type(advice.text).__name__}, not str"
    if advice.reason is not None and not isinstance(advice.reason, str):
        return f"reason is {type(advice.reason).__name__}, not str"
    confidence = advice.confidence
    if confidence is not None and (
        type(confidence) not in (int, float) or not 0.0 <= confidence <= 1.0
    ):
        return f"confidence {confidence!r:.40} is not a number in 0..1"
    for name in ("valid_for_m", "then_valid_for_m"):
        metres = getattr(advice, name)
        if metres is not None and (type(metres) not in (int, float) or not 0 <= metres < math.inf):
            return f"{name} {metres!r:.40} is not a finite number >= 0"
    if advice.then_command is not None and not isinstance(advice.then_command, Command):
        return f"then_command {advice.then_command!r:.40} is not a Command"
    problem = next_decision_problem(
        advice.command, advice.valid_for_m, advice.then_command, advice.then_valid_for_m
    )
    return None if problem is None else ": ".join(problem)


def _bounded(text: str) -> str:
    if len(text) <= MAX_REASONING_CHARS:
        return text
    return text[: MAX_REASONING_CHARS - 1] + "…"
