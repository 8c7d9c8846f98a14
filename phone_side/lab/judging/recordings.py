"""Recorded frames with the command they should get, from either kind of recording.

- An MCAP drive (`record` / `drive --record x.mcap`): in the simulator each frame's meta holds
  the oracle's command, the label; off it, a teleop recording's frames take the label of the
  route they were recorded in (the operator's). A policy drive on a real car has no labels:
  its commands are the car's own, and judging advisors against them would score agreement
  with the car, not with the hallway.
- A dataset folder (`record DIR`, `collect`, `import-openbot`) or one route in it: each frame
  takes its route's label.

Frames keep their JPEG bytes as recorded; they are decoded only when an advisor is shown one.
"""

from __future__ import annotations

import base64
import json
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata
from mcap.stream_reader import StreamReader

from phone_side.car.dataset import DatasetError, load_dataset, load_route
from shared import CodriverError, Command

log = logging.getLogger(__name__)


class RecordingError(CodriverError):
    """A recording that cannot be judged; the message names the file and why."""


@dataclass(frozen=True, slots=True)
class RecordedFrame:
    recording: str  # the file or route it came from, for tables and the contact sheet
    index: int  # the frame's place in its recording
    t_capture_ns: int
    jpeg: bytes
    label: Command
    meta: dict[str, Any] | None  # the simulator's ground truth, where recorded


@dataclass(frozen=True, slots=True)
class Recording:
    name: str
    camera_profile: str
    labels: str  # where the labels come from: "oracle", "teleop" or "route"
    frames: list[RecordedFrame]


def read_recording(path: str | Path) -> Recording:
    """An MCAP file, a dataset folder or one route folder; RecordingError if it has no frames
    or no labels."""
    path = Path(path)
    if path.suffix == ".mcap":
        recording = _read_mcap(path)
    elif path.is_dir():
        recording = _read_routes(path)
    else:
        raise RecordingError(f"{path}: not an .mcap file or a dataset folder")
    if not recording.frames:
        raise RecordingError(f"{path}: no labelled frames")
    return recording


_TOPICS = ("/route", "/camera", "/camera/meta")  # what labelled frames are read from


def _read_mcap(path: Path) -> Recording:
    try:
        try:
            info, messages = _indexed(path)
        except McapError:  # no index at the end: a recording cut short; scan what it holds
            info, messages = _scanned(path)
            log.warning("%s is unfinished (no index): %d messages read", path, len(messages))
        if info is None:
            raise RecordingError(f"{path}: not a codriver recording (no codriver metadata)")
        frames = list(_mcap_frames(path, messages, info.get("commands")))
    except (McapError, OSError, ValueError, KeyError) as err:  # corrupt, unreadable
        why = str(err) or type(err).__name__
        raise RecordingError(f"{path}: cannot read it as MCAP: {why}") from None
    labels = "oracle" if frames and frames[0].meta and "oracle" in frames[0].meta else "teleop"
    return Recording(path.name, info.get("camera_profile", "sim"), labels, frames)


def _indexed(path: Path) -> tuple[dict[str, str] | None, list[tuple[str, bytes]]]:
    """The codriver metadata and the messages of the topics read, in the order written."""
    with path.open("rb") as f:
        reader = make_reader(f)
        info = next((m.metadata for m in reader.iter_metadata() if m.name == "codriver"), None)
        messages = reader.iter_messages(topics=_TOPICS, log_time_order=False)
        return info, [(channel.topic, message.data) for _, channel, message in messages]


def _scanned(path: Path) -> tuple[dict[str, str] | None, list[tuple[str, bytes]]]:
    """As `_indexed`, record by record up to where the file was cut."""
    info, topics, messages = None, {}, []
    with path.open("rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Metadata) and record.name == "codriver":
                    info = record.metadata
                elif isinstance(record, Channel):
                    topics[record.id] = record.topic
                elif isinstance(record, Message) and topics.get(record.channel_id) in _TOPICS:
                    messages.append((topics[record.channel_id], record.data))
        except McapError:  # EndOfFile, or a record torn in two: the end of what was written
            pass
    return info, messages


def _mcap_frames(
    path: Path, messages: list[tuple[str, bytes]], commands: str | None
) -> Iterator[RecordedFrame]:
    """Pairs each /camera image with its /camera/meta; labels as the module says."""
    route_label: Command | None = None
    jpeg: bytes | None = None
    index = 0
    for topic, data in messages:
        if topic == "/route":
            route = json.loads(data)
            route_label = Command(route["label"]) if route["event"] == "start" else None
        elif topic == "/camera":
            jpeg = base64.b64decode(json.loads(data)["data"])
        elif topic == "/camera/meta" and jpeg is not None:
            frame = json.loads(data)
            meta = frame["meta"]
            if meta is not None and "oracle" in meta:
                label: Command | None = Command(meta["oracle"])
            elif commands == "teleop":
                label = route_label
            else:
                raise RecordingError(
                    f"{path}: a policy drive without the simulator's oracle has no labels to "
                    "judge against (record by teleop, or in the simulator)"
                )
            if label is not None:
                yield RecordedFrame(path.name, index, frame["t_capture_ns"], jpeg, label, meta)
                index += 1
            jpeg = None


def _read_routes(path: Path) -> Recording:
    try:
        one = load_route(path) if (path / "route.json").exists() else None
        routes = [one] if one is not None else load_dataset(path).routes
    except DatasetError as err:
        raise RecordingError(str(err)) from None
    frames = []
    for route in routes:
        for i, f in enumerate(route.frames):
            try:
                jpeg = Path(f.image_path).read_bytes()
            except OSError as err:
                raise RecordingError(f"{f.image_path}: {err.strerror}") from None
            frames.append(RecordedFrame(route.id, i, f.t_ns, jpeg, route.label, None))
    profile = routes[0].camera_profile if routes else "sim"
    return Recording(path.name, profile, "route", frames)
