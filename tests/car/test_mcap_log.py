"""MCAP recordings: every channel has its schema, every message fits it, nothing is lost, and
a file is never overwritten. Read back with the `mcap` package's own reader."""

from __future__ import annotations

import base64
import dataclasses
import json
import time
from collections import Counter
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from mcap.reader import make_reader

from phone_side.car.cameras import CameraFrame
from phone_side.car.control_loop import ControlLoop
from phone_side.car.mcap_log import SCHEMAS, McapLog
from phone_side.car.settings import DriveSettings
from shared import Command, ManualClock, decode_jpeg
from tests.car.helpers import VEHICLE, FakeCamera, FakeLink, FakePolicy, RecordingActuator

TICKS = 40
# Foxglove finds its panels' messages by these names; ours are codriver.*.
FOXGLOVE = {"/camera": "foxglove.CompressedImage", "/pose": "foxglove.PoseInFrame"}
TOPICS = {"/camera", "/camera/meta", "/controls", "/advisor/instruction", "/telemetry",
          "/odometry", "/pose", "/route"}  # fmt: skip


def read_back(path: Path) -> tuple[dict[str, Any], dict[str, list[dict[str, Any]]]]:
    """The file's codriver metadata, and its messages by topic (each checked on its schema)."""
    by_topic: dict[str, list[dict[str, Any]]] = {}
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert {c.topic for c in summary.channels.values()} == TOPICS  # even those unused
        for channel in summary.channels.values():
            name = summary.schemas[channel.schema_id].name
            assert name == FOXGLOVE.get(channel.topic, name) and name.startswith(
                "foxglove." if channel.topic in FOXGLOVE else "codriver."
            )
        (metadata,) = [m.metadata for m in reader.iter_metadata() if m.name == "codriver"]
        counts = {
            summary.channels[c].topic: n
            for c, n in summary.statistics.channel_message_counts.items()
        }
        for schema, channel, message in reader.iter_messages():
            assert schema is not None and channel.message_encoding == "json"
            assert schema.encoding == "jsonschema"
            assert schema.name == SCHEMAS[channel.topic][0]
            decoded = json.loads(message.data)
            jsonschema.validate(decoded, json.loads(schema.data))
            assert message.log_time == message.publish_time
            by_topic.setdefault(channel.topic, []).append(decoded)
    assert counts == {topic: len(messages) for topic, messages in by_topic.items()}
    if by_topic:  # the file's time span is the drive's: no message stamped before it
        assert summary.statistics.message_start_time == min(
            f["t_capture_ns"] for f in by_topic["/camera/meta"]
        )
    return dict(metadata), by_topic


class PosedCamera(FakeCamera):
    """Frames whose meta has the simulator's pose and oracle command."""

    def capture(self) -> CameraFrame:
        frame = super().capture()
        meta = {"x_m": 0.5 * frame.index, "y_m": 0.1, "yaw_rad": 0.2, "oracle": "LEFT"}
        self._latest = dataclasses.replace(frame, meta=meta)
        return self._latest


def record(
    log: McapLog,
    ticks: int,
    *,
    camera_type: type[FakeCamera] = FakeCamera,
    link: FakeLink | None = None,
    route: bool = True,
    pause_s: float = 0.0,
) -> McapLog:
    """A fake car drives `ticks` ticks into `log`, then closes it: in one route labelled LEFT
    (unless not `route`); with a `link`, the advisor answers the newest frame every 10 ticks,
    RIGHT."""
    clock = ManualClock(1_000_000_000)
    camera = camera_type(clock, shape=(160, 320))
    loop = ControlLoop(
        DriveSettings(), vehicle=VEHICLE, camera=camera, actuator=RecordingActuator(),
        policy=FakePolicy(), clock=clock, link=link,
    )  # fmt: skip
    if route:
        log.start_route(Command.LEFT)
    for tick in range(ticks):
        camera.capture()
        log(loop.tick())
        clock.advance_s(1 / 30)
        if link is not None and link.frames and tick % 10 == 0:
            link.answer(link.frames[-1], Command.RIGHT)
        time.sleep(pause_s)
    log.close()
    return log


def new_log(path: Path, commands: str = "policy") -> McapLog:
    return McapLog(path, vehicle=VEHICLE, camera_profile="sim", commands=commands)


def test_a_drive_writes_every_channel_with_its_schema(tmp_path: Path) -> None:
    path = tmp_path / "drive.mcap"
    log = record(new_log(path), TICKS, link=FakeLink())
    metadata, topics = read_back(path)
    assert metadata == {"vehicle": VEHICLE, "camera_profile": "sim", "commands": "policy"}
    counts = Counter({topic: len(messages) for topic, messages in topics.items()})
    assert counts["/camera"] == counts["/camera/meta"] == counts["/controls"] == TICKS
    assert counts["/odometry"] == TICKS and counts["/route"] == 2
    assert counts["/telemetry"] >= 1 and "/pose" not in counts  # no pose off the simulator
    assert log.ticks_dropped == 0
    image = topics["/camera"][5]
    assert set(image) == {"timestamp", "frame_id", "data", "format"}  # Foxglove's fields
    assert image["format"] == "jpeg" and image["frame_id"] == "camera"
    assert decode_jpeg(base64.b64decode(image["data"])).shape == (160, 320, 3)
    answers = topics["/advisor/instruction"]
    assert answers and all(a["command"] == "RIGHT" and a["latency_s"] >= 0 for a in answers)
    sources = Counter(c["source"] for c in topics["/controls"])
    assert sources["policy"] >= 1 and sources["advisor"] >= 1  # before and after advice came
    advised = [c for c in topics["/controls"] if c["source"] == "advisor"]
    assert all(c["command"] == "RIGHT" and c["advice_frame_seq"] >= 1 for c in advised)
    assert [r["event"] for r in topics["/route"]] == ["start", "stop"]
    assert {r["label"] for r in topics["/route"]} == {"LEFT"}


def test_the_simulators_pose_goes_to_a_foxglove_pose(tmp_path: Path) -> None:
    path = tmp_path / "sim.mcap"
    record(new_log(path), 3, camera_type=PosedCamera)
    _, topics = read_back(path)
    poses = topics["/pose"]
    assert [p["pose"]["position"]["x"] for p in poses] == [0.0, 0.5, 1.0]
    assert poses[0]["frame_id"] == "hallway"
    assert poses[0]["pose"]["orientation"]["w"] == pytest.approx(0.995, abs=1e-3)
    assert topics["/camera/meta"][1]["meta"]["oracle"] == "LEFT"


def test_ticks_outside_a_route_are_not_written(tmp_path: Path) -> None:
    path = tmp_path / "idle.mcap"
    record(new_log(path, "teleop"), 1, route=False)
    metadata, topics = read_back(path)
    assert metadata["commands"] == "teleop" and topics == {}


def test_an_existing_file_is_not_overwritten(tmp_path: Path) -> None:
    path = tmp_path / "kept.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(FileExistsError):
        McapLog(path, vehicle=VEHICLE, camera_profile="sim", commands="policy")
    assert path.read_bytes() == b"precious"
    with pytest.raises(ValueError, match="commands must be one of"):
        McapLog(tmp_path / "new.mcap", vehicle=VEHICLE, camera_profile="sim", commands="me")


def test_a_teleop_recording_says_the_operator_drove(tmp_path: Path) -> None:
    path = tmp_path / "teleop.mcap"
    record(new_log(path, "teleop"), 3)
    _, topics = read_back(path)
    assert {c["source"] for c in topics["/controls"]} == {"teleop"}


class FullDisk(McapLog):
    """A writer whose second message finds the disk full."""

    writes = 0

    def _write(self, topic: str, t_ns: int, message: dict[str, Any]) -> None:
        self.writes += 1
        if self.writes == 2:
            raise OSError(28, "No space left on device")
        super()._write(topic, t_ns, message)


def test_a_write_error_stops_the_recording_with_a_line_and_the_drive_goes_on(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    log = FullDisk(tmp_path / "full.mcap", vehicle=VEHICLE, camera_profile="sim", commands="policy")
    record(log, 10, pause_s=0.01)  # close() returns, and closes the file
    assert log.failed == "OSError: [Errno 28] No space left on device"
    assert log.ticks_dropped >= 1 and any("recording stopped" in m for m in caplog.messages)
