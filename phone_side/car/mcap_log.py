"""Drives as MCAP files that Foxglove opens as they are (docs/recordings.md).

`McapLog` is a tick hook of the control loop: each tick's report goes on a short queue, and a
writer thread turns it into messages on the topics below (JSON messages, each channel with its
JSON schema; the camera and the pose in Foxglove's well-known schemas, so its image and 3D
panels show them without a converter). The queue drops (and counts) ticks when the disk falls
behind, so the loop never waits on the disk. A file is written from start to end: MCAP's index
and statistics come at `close()`; a crash leaves a file the reader can still scan, not index.

Ticks are written only between `start_route` and `stop_route`, as the dataset recorder does,
so `record` and `drive --record` treat both formats alike; each route's start and end is a
message on /route with its label.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import logging
import math
import queue
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from phone_side.car.control_loop import TickReport
from shared import Command, Instruction, Mode, Telemetry, encode_jpeg

log = logging.getLogger(__name__)

PROFILE = "codriver"
METADATA_NAME = "codriver"
COMMANDERS = ("teleop", "policy")  # who chose the commands on /controls

_TIME = {
    "type": "object",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
}
_NUMBER = {"type": "number"}
_MAYBE_NUMBER = {"type": ["number", "null"]}
_MAYBE_TEXT = {"type": ["string", "null"]}
_MAYBE_COMMAND = {"type": ["string", "null"], "enum": [*(c.value for c in Command), None]}


def _object(title: str, description: str, **properties: Any) -> dict[str, Any]:
    """A schema as Foxglove publishes theirs: every field described, none required."""
    return {
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
    }


def _ours(title: str, description: str, **properties: Any) -> dict[str, Any]:
    """One of codriver's schemas: every field is always written, so each is required."""
    return {**_object(title, description, **properties), "required": list(properties)}


def _xyz(*names: str) -> dict[str, Any]:
    return {"type": "object", "properties": {name: _NUMBER for name in names}}


# topic -> (schema name, JSON schema); the foxglove.* ones follow Foxglove's published schemas.
SCHEMAS: dict[str, tuple[str, dict[str, Any]]] = {
    "/camera": (
        "foxglove.CompressedImage",
        _object(
            "foxglove.CompressedImage", "A compressed image",
            timestamp=_TIME, frame_id={"type": "string"},
            data={"type": "string", "contentEncoding": "base64"}, format={"type": "string"},
        ),
    ),
    "/camera/meta": (
        "codriver.FrameMeta",
        _ours(
            "codriver.FrameMeta", "The camera frame's index and, in the simulator, ground truth",
            frame_index={"type": "integer"}, t_capture_ns={"type": "integer"},
            meta={"type": ["object", "null"]},
        ),
    ),
    "/controls": (
        "codriver.Controls",
        _ours(
            "codriver.Controls", "What the car applied this tick, and where its command came from",
            mode={"type": "string"}, steering=_NUMBER, throttle=_NUMBER, command=_MAYBE_COMMAND,
            source={"type": "string", "enum": ["advisor", "policy", "teleop", "stopped"]},
            decision_ahead={"type": "boolean"}, waiting={"type": "boolean"},
            instruction_age_s=_MAYBE_NUMBER, advice_frame_seq={"type": ["integer", "null"]},
            stop_reasons={"type": "array", "items": {"type": "string"}},
        ),
    ),
    "/advisor/instruction": (
        "codriver.Instruction",
        _ours(
            "codriver.Instruction", "An advisor's answer the car accepted, with its reasoning",
            frame_seq={"type": "integer"}, t_capture_ns={"type": "integer"},
            command=_MAYBE_COMMAND, confidence=_MAYBE_NUMBER, backend={"type": "string"},
            model={"type": "string"}, server={"type": "string"}, reasoning=_MAYBE_TEXT,
            valid_for_m=_MAYBE_NUMBER, then_command=_MAYBE_COMMAND, then_valid_for_m=_MAYBE_NUMBER,
            latency_s=_NUMBER,
        ),
    ),
    "/telemetry": (
        "codriver.Telemetry",
        _ours(
            "codriver.Telemetry", "The car's telemetry message, as sent to the advisor",
            mode={"type": "string"}, steering=_NUMBER, throttle=_NUMBER, command=_MAYBE_COMMAND,
            instruction_age_s=_MAYBE_NUMBER, loop_hz=_NUMBER,
        ),
    ),
    "/odometry": (
        "codriver.Odometry",
        _ours("codriver.Odometry", "Distance driven (odometer)", distance_m=_NUMBER),
    ),
    "/pose": (
        "foxglove.PoseInFrame",
        _object(
            "foxglove.PoseInFrame", "The car's pose in the hallway (the simulator knows it)",
            timestamp=_TIME, frame_id={"type": "string"},
            pose={
                "type": "object",
                "properties": {
                    "position": _xyz("x", "y", "z"), "orientation": _xyz("x", "y", "z", "w"),
                },
            },
        ),
    ),
    "/route": (
        "codriver.Route",
        _ours(
            "codriver.Route", "A recorded route starts or ends",
            event={"type": "string", "enum": ["start", "stop"]}, route_id={"type": "string"},
            label={"type": "string", "enum": [c.value for c in Command]},
        ),
    ),
}  # fmt: skip


def _time(t_ns: int) -> dict[str, int]:
    sec, nsec = divmod(max(0, t_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def tick_messages(
    report: TickReport, jpeg_quality: int, commands: str = "policy"
) -> list[tuple[str, int, dict[str, Any]]]:
    """The (topic, log time ns, message) of one tick, in the schemas above; `commands` names
    who drives when the car is not advised (McapLog)."""
    out: list[tuple[str, int, dict[str, Any]]] = []
    frame = report.frame
    if frame is not None:
        t_ns = frame.t_capture_ns
        jpeg = base64.b64encode(encode_jpeg(frame.image_rgb, jpeg_quality)).decode("ascii")
        image = {"timestamp": _time(t_ns), "frame_id": "camera", "data": jpeg, "format": "jpeg"}
        out.append(("/camera", t_ns, image))
        meta = {"frame_index": frame.index, "t_capture_ns": t_ns, "meta": frame.meta}
        out.append(("/camera/meta", t_ns, meta))
        if frame.meta is not None and "x_m" in frame.meta:
            out.append(("/pose", t_ns, _pose(t_ns, frame.meta)))
    out.append(("/controls", report.t_ns, _controls(report, commands)))
    out.append(("/odometry", report.t_ns, {"distance_m": report.odometer_m}))
    for answer in report.answers:
        out.append(("/advisor/instruction", report.t_ns, _answer(answer, report.t_ns)))
    if report.telemetry is not None:
        out.append(("/telemetry", report.telemetry.t_ns, _telemetry(report.telemetry)))
    return out


def _value(command: Command | None) -> str | None:
    return None if command is None else command.value


def _pose(t_ns: int, meta: dict[str, Any]) -> dict[str, Any]:
    half_yaw = float(meta.get("yaw_rad", 0.0)) / 2
    position = {"x": meta["x_m"], "y": meta.get("y_m", 0.0), "z": 0.0}
    orientation = {"x": 0.0, "y": 0.0, "z": math.sin(half_yaw), "w": math.cos(half_yaw)}
    pose = {"position": position, "orientation": orientation}
    return {"timestamp": _time(t_ns), "frame_id": "hallway", "pose": pose}


def _controls(report: TickReport, commands: str) -> dict[str, Any]:
    d = report.decision
    own = "teleop" if commands == "teleop" else "policy"
    return {
        "mode": d.mode.value,
        "steering": d.steering,
        "throttle": d.throttle,
        "command": _value(d.command),
        "source": {Mode.ADVISED: "advisor", Mode.FALLBACK: own}.get(d.mode, "stopped"),
        "decision_ahead": d.decision_ahead,
        "waiting": d.waiting,
        "instruction_age_s": report.instruction_age_s,
        "advice_frame_seq": None if report.held is None else report.held.frame_seq,
        "stop_reasons": list(d.stop_reasons),
    }


def _telemetry(t: Telemetry) -> dict[str, Any]:
    return {
        "mode": t.mode.value,
        "steering": t.steering,
        "throttle": t.throttle,
        "command": _value(t.command),
        "instruction_age_s": t.instruction_age_s,
        "loop_hz": t.loop_hz,
    }


def _answer(instruction: Instruction, now_ns: int) -> dict[str, Any]:
    keep = SCHEMAS["/advisor/instruction"][1]["properties"]
    message = {k: v for k, v in dataclasses.asdict(instruction).items() if k in keep}
    message["command"] = _value(instruction.command)
    message["then_command"] = _value(instruction.then_command)
    message["latency_s"] = (now_ns - instruction.t_capture_ns) / 1e9
    return message


class McapLog:
    """Writes the drive into one new MCAP file at `path` (an existing file is refused).

    `commands` says who chose the commands on /controls: "teleop" (an operator's route
    labels: ground truth a judge may score advisors against) or "policy" (the car's own or
    its advisor's: not ground truth). In the simulator the frame meta carries the oracle's.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        vehicle: str,
        camera_profile: str,
        commands: str,
        jpeg_quality: int = 90,
        queue_ticks: int = 60,
        chunk_bytes: int = 1 << 20,
    ) -> None:
        if commands not in COMMANDERS:
            raise ValueError(f"commands must be one of {COMMANDERS}, got {commands!r}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("xb")  # no silent overwrite
        # A crash loses the chunk being filled (about 5 s of a drive at 1 MB).
        self._writer = Writer(self._file, chunk_size=chunk_bytes, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="codriver")
        self._channels: dict[str, int] = {}
        for topic, (name, schema) in SCHEMAS.items():
            schema_id = self._writer.register_schema(
                name, "jsonschema", json.dumps(schema).encode()
            )
            self._channels[topic] = self._writer.register_channel(topic, "json", schema_id)
        self._writer.add_metadata(
            METADATA_NAME,
            {"vehicle": vehicle, "camera_profile": camera_profile, "commands": commands},
        )
        self.jpeg_quality = jpeg_quality
        self.commands = commands
        self.failed: str | None = None  # why the writer stopped, if it did
        self._queue: queue.Queue[TickReport | tuple[str, str, Command] | None] = queue.Queue()
        self._queue_ticks = queue_ticks
        self._route: tuple[str, Command] | None = None  # the route being recorded
        self._route_number = 0
        self._last_t_ns = 0
        self.routes_written: list[str] = []
        self.ticks_dropped = 0
        self.messages_written: Counter[str] = Counter()
        self._worker = threading.Thread(target=self._write_forever, name="mcap-log", daemon=True)
        self._worker.start()

    @property
    def recording(self) -> bool:
        return self._route is not None

    def start_route(self, label: Command) -> str:
        """Begin a route labelled `label` (ends the current one first); returns its id."""
        self.stop_route()
        self._route_number += 1
        stamp = time.strftime("%Y%m%d-%H%M%S")  # wall time, for the id only
        route_id = f"{stamp}-{label.value.lower()}-{self._route_number:03d}"
        self._route = (route_id, Command(label))
        self._queue.put(("start", *self._route))
        self.routes_written.append(route_id)
        return route_id

    def stop_route(self) -> None:
        if self._route is not None:
            self._queue.put(("stop", *self._route))
            self._route = None

    def __call__(self, report: TickReport) -> None:
        """Queue one tick of the current route; never blocks (drops when the disk lags)."""
        if self._route is None:
            return
        if self.failed is not None or self._queue.qsize() >= self._queue_ticks:
            self.ticks_dropped += 1
            return
        self._queue.put(report)

    def close(self) -> None:
        """Finish the route, write the index and statistics, close the file (left without
        its index if the writer failed or is stuck: readers can still scan it)."""
        self.stop_route()
        self._queue.put(None)
        self._worker.join(timeout=30.0)
        try:
            if self._worker.is_alive():
                log.error("%s: the writer is stuck; the file is left without its index", self.path)
            elif self.failed is None:
                self._writer.finish()  # type: ignore[no-untyped-call]  # unannotated in mcap
        finally:
            self._file.close()
        written = sum(self.messages_written.values())
        log.info("wrote %s: %d messages, %d ticks dropped", self.path, written, self.ticks_dropped)

    def _write_forever(self) -> None:
        try:
            self._write_items()
        except Exception as err:  # a full disk, a meta value JSON cannot hold: stop, say why
            self.failed = f"{type(err).__name__}: {err}"
            log.error("%s: recording stopped: %s", self.path, self.failed)

    def _write_items(self) -> None:
        start: dict[str, Any] | None = None  # a route's start, stamped with its first tick
        while (item := self._queue.get()) is not None:
            if isinstance(item, tuple):
                event, route_id, label = item
                route = {"event": event, "route_id": route_id, "label": label.value}
                if event == "start":
                    start = route
                elif start is None:  # a route with ticks: its end, at its last tick
                    self._write("/route", self._last_t_ns, route)
                else:  # a route without a tick holds nothing: neither end is written
                    start = None
                continue
            try:
                messages = tick_messages(item, self.jpeg_quality, self.commands)
            except ValueError as err:  # a frame the JPEG codec refuses
                self.ticks_dropped += 1
                log.debug("tick not recorded: %s", err)
                continue
            if start is not None:
                self._write("/route", min(t_ns for _, t_ns, _ in messages), start)
                start = None
            for topic, t_ns, message in messages:
                self._write(topic, t_ns, message)

    def _write(self, topic: str, t_ns: int, message: dict[str, Any]) -> None:
        self._last_t_ns = max(self._last_t_ns, t_ns)
        data = json.dumps(message, separators=(",", ":")).encode()
        self._writer.add_message(self._channels[topic], t_ns, data, t_ns)
        self.messages_written[topic] += 1
