"""`codriver-car drive` and `record`: flags, episodes, recording, errors, and the advised drive
through zenoh (with the stand-in advisor), on a fast fake simulator and a fake policy."""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

import pytest

from phone_side.car import drive_cli, record_cli
from phone_side.car.dataset import load_dataset
from phone_side.car.platforms import Platform
from phone_side.car.platforms import build_platform as real_build_platform
from phone_side.cli import build_parser, main
from phone_side.lab.sim.platform import SimPlatform
from shared import Clock, Command
from tests.car.helpers import FakePolicy, FakeSim
from tests.car.test_end_to_end import Responder
from tests.car.test_mcap_log import read_back
from tests.conftest import Loopback, free_tcp_port


@pytest.fixture
def fake_car(monkeypatch: pytest.MonkeyPatch) -> list[FakeSim]:
    """Swap the simulator for a fast fake (episodes of 60 steps: 2 s at 30 Hz, time for a
    connecting peer to find the advisor) and the policy for a fake."""
    sims: list[FakeSim] = []

    def build_platform(args: argparse.Namespace, clock: Clock, rate_hz: float) -> Platform:
        if args.platform != "sim":
            return real_build_platform(args, clock, rate_hz)
        sim = FakeSim(steps_to_goal=60)
        sims.append(sim)
        adapter = SimPlatform(sim, clock)
        return adapter.as_platform()

    monkeypatch.setattr(drive_cli, "build_platform", build_platform)
    monkeypatch.setattr(drive_cli, "load_policy", lambda settings: FakePolicy())
    return sims


def test_interface_flags_parse() -> None:
    args = build_parser().parse_args(
        [
            "drive",
            "--platform",
            "sim",
            "--scenario",
            "S010",
            "--connect",
            "tcp/127.0.0.1:7447",
            "--vehicle",
            "car-1",
            "--advisor",
            "none",
            "--episodes",
            "3",
            "--rate",
            "30",
            "--telemetry-hz",
            "5",
            "--advise-hz",
            "10",
            "--inflight",
            "2",
            "--max-age",
            "1.5",
            "--jpeg-quality",
            "70",
            "--fallback-throttle-scale",
            "0.5",
            "--max-throttle",
            "0.6",
            "--policy",
            "m.pt",
            "--camera",
            "0",
            "--serial",
            "/dev/ttyACM0",
            "--record",
            "out",
        ]
    )
    settings = drive_cli.settings_from_args(args, advise=True)
    assert (settings.inflight, settings.max_age_s, settings.max_throttle) == (2, 1.5, 0.6)
    assert (settings.fallback_throttle_scale, settings.jpeg_quality) == (0.5, 70)
    assert (settings.policy, settings.camera_stall_s) == ("m.pt", 0.5)  # given, and a default
    assert settings.missed_deadlines_limit(stepped=True) == 0
    assert settings.missed_deadlines_limit(stepped=False) == 5
    assert drive_cli.settings_from_args(args, advise=False).advise_hz == 0.0
    assert (args.episodes, args.serial, args.record) == (3, "/dev/ttyACM0", "out")
    assert args.connect == ["tcp/127.0.0.1:7447"]
    record = build_parser().parse_args(["record", "routes", "--platform", "dry-run"])
    assert record.out == "routes" and record.label is Command.MIDDLE


def test_sim_episodes_without_advisor(
    fake_car: list[FakeSim], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["drive", "--advisor", "none", "--episodes", "2", "--rate", "100", "--seed", "4"]
    assert main([*argv, "--record", str(tmp_path), "--label", "LEFT"]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("episode")]
    assert lines[0].startswith("episode 0 seed 4: success (goal line reached)")
    assert lines[1].startswith("episode 1 seed 5: success")
    assert fake_car[0].seeds == [4, 5]
    routes = load_dataset(tmp_path).routes
    assert [r.label for r in routes] == [Command.LEFT, Command.LEFT]
    assert all(len(r.frames) >= 10 for r in routes)


def test_missing_camera_is_one_clear_line(
    fake_car: list[FakeSim], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = str(tmp_path / "nope.mp4")
    assert main(["drive", "--platform", "dry-run", "--advisor", "none", "--camera", missing]) == 2
    out = capsys.readouterr().out.strip().splitlines()
    assert out == [f"codriver-car drive: error: cannot open camera source {missing!r}"]


def test_bad_flag_value_is_one_clear_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["drive", "--advisor", "none", "--inflight", "0"]) == 2
    assert capsys.readouterr().out.strip() == "codriver-car drive: error: --inflight must be >= 1"


def test_advised_drive_through_zenoh(
    fake_car: list[FakeSim], loopback: Loopback, capsys: pytest.CaptureFixture[str]
) -> None:
    responder = Responder(loopback.server, command=Command.RIGHT)
    try:
        argv = ["drive", "--connect", loopback.endpoint, "--episodes", "1", "--advise-hz", "30"]
        assert main(argv) == 0
    finally:
        responder.close()
    line = next(li for li in capsys.readouterr().out.splitlines() if li.startswith("episode"))
    assert line.startswith("episode 0 seed 0: success")
    assert "advised 0 " not in line  # some ticks ran advised
    assert responder.frames, "frames reached the advisor"


class ScriptedTerminal:
    """Stands in for TerminalKeys: a key script, one chunk per read; '' reads wait a little."""

    def __init__(self) -> None:
        self.chunks = ["1", "ww", "r", "", "", "", "r", "q"]

    def __enter__(self) -> ScriptedTerminal:
        return self

    def __exit__(self, *exc: object) -> None:
        pass

    def read_keys(self, timeout_s: float) -> str:
        chunk = self.chunks.pop(0) if self.chunks else "q"
        if not chunk:
            time.sleep(0.05)
        return chunk


def test_record_by_keyboard(
    fake_car: list[FakeSim], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(record_cli, "TerminalKeys", ScriptedTerminal)
        assert main(["record", str(tmp_path), "--rate", "100"]) == 0
    assert "routes into" in capsys.readouterr().out
    routes = load_dataset(tmp_path).routes
    assert fake_car, "drove the fake simulator"
    assert routes and {r.label for r in routes} == {Command.LEFT}
    assert all(f.throttle == 0.2 for r in routes for f in r.frames)


def test_drive_and_record_write_mcap_when_asked(
    fake_car: list[FakeSim], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    drive_argv = ["drive", "--advisor", "none", "--episodes", "2", "--rate", "100"]
    assert main([*drive_argv, "--record", str(tmp_path / "drive.mcap"), "--label", "RIGHT"]) == 0
    metadata, topics = read_back(tmp_path / "drive.mcap")
    assert metadata["commands"] == "policy"
    assert [(r["event"], r["label"]) for r in topics["/route"]] == [
        ("start", "RIGHT"), ("stop", "RIGHT"), ("start", "RIGHT"), ("stop", "RIGHT"),
    ]  # fmt: skip
    assert len(topics["/camera"]) >= 10 and topics["/pose"]  # the simulator knows its pose
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(record_cli, "TerminalKeys", ScriptedTerminal)
        assert main(["record", str(tmp_path / "teleop.mcap"), "--rate", "100"]) == 0
    metadata, topics = read_back(tmp_path / "teleop.mcap")
    assert metadata["commands"] == "teleop"
    assert topics["/controls"] and {c["command"] for c in topics["/controls"]} == {"LEFT"}
    assert {c["throttle"] for c in topics["/controls"]} == {0.2}


class FakePresence:
    def __init__(self) -> None:
        self.advisor_present = False
        self.connected = False


def test_no_advisor_is_said_soon_naming_the_endpoint_and_again_later(
    caplog: pytest.LogCaptureFixture,
) -> None:
    now = [100.0]
    link = FakePresence()
    watch = drive_cli.AdvisorWatch(link, "at tcp/10.0.0.2:7447", now_s=lambda: now[0])
    caplog.set_level(logging.INFO, logger="phone_side.car.drive_cli")

    def advance(seconds: float) -> list[str]:
        caplog.clear()
        for _ in range(round(seconds * 10)):
            now[0] += 0.1
            watch()
        return [record.getMessage() for record in caplog.records]

    assert advance(2.5) == []  # a connecting peer gets a moment
    (first,) = advance(1.0)
    assert "nothing answers at tcp/10.0.0.2:7447" in first and "policy alone" in first
    assert advance(25.0) == []  # not every tick
    link.connected = True
    (again,) = advance(10.0)
    assert "connected at tcp/10.0.0.2:7447, but no advisor subscribes" in again
    link.advisor_present = True
    (found,) = advance(2.0)
    assert found.startswith("advisor found at tcp/10.0.0.2:7447")
    assert advance(60.0) == []


def test_drive_with_nothing_at_the_endpoint_says_so(
    fake_car: list[FakeSim], caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(drive_cli, "NO_ADVISOR_FIRST_S", 0.5)
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    caplog.set_level(logging.WARNING, logger="phone_side.car.drive_cli")
    assert main(["drive", "--connect", endpoint, "--episodes", "1"]) == 0
    warnings = [r.getMessage() for r in caplog.records if "no advisor" in r.getMessage()]
    assert warnings and f"nothing answers at {endpoint}" in warnings[0]
