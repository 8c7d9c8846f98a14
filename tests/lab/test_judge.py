"""`codriver-car judge`: recorded frames through real advisor servers, scored against labels.

The recordings are built here the way a user makes them: the simulator at every lighting
preset through the control loop into MCAP (labels: the oracle's), a teleop MCAP off the
simulator (labels: the route's), and a dataset folder (labels: the route's)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from phone_side.car.control_loop import ControlLoop
from phone_side.car.dataset import RouteWriter
from phone_side.car.mcap_log import McapLog
from phone_side.car.settings import DriveSettings
from phone_side.cli import main
from phone_side.lab.judging.asking import Asker
from phone_side.lab.judging.judge_cli import AdvisorSpec, parse_advisor
from phone_side.lab.judging.recordings import RecordedFrame, RecordingError, read_recording
from phone_side.lab.sim.hallway_sim import HallwaySim
from phone_side.lab.sim.platform import SimPlatform
from phone_side.lab.sim.scenario import LIGHTING_PRESETS
from shared import CodriverError, Command, ManualClock, encode_jpeg
from tests.car.helpers import VEHICLE, FakeCamera, FakeLink, FakePolicy, RecordingActuator

TICKS = 30
ORACLE = "oracle=--backend oracle"
VISION = "vision=--backend vision"


def record_sim(path: Path, lighting: str, ticks: int = TICKS) -> Path:
    clock = ManualClock(1_000_000_000)
    with SimPlatform(HallwaySim("zigzag", lighting=lighting), clock) as sim:
        platform = sim.as_platform()
        sim.reset(0)
        loop = ControlLoop(
            DriveSettings(), vehicle=VEHICLE, camera=platform.camera, actuator=platform.actuator,
            policy=FakePolicy(steer=0.0, throttle=0.5), clock=clock, odometer=platform.odometer,
            stepped=True,
        )  # fmt: skip
        log = McapLog(path, vehicle=VEHICLE, camera_profile="sim", commands="policy")
        log.start_route(Command.MIDDLE)
        for _ in range(ticks):
            log(loop.tick())
            clock.advance_s(1 / 30)
        log.close()
    return path


def record_off_sim(
    path: Path, commands: str, label: Command = Command.LEFT, ticks: int = 6, **log_options: Any
) -> Path:
    """A drive off the simulator: frames without meta, in one route labelled `label`."""
    clock = ManualClock(1_000_000_000)
    camera = FakeCamera(clock, shape=(160, 320))
    loop = ControlLoop(
        DriveSettings(), vehicle=VEHICLE, camera=camera, actuator=RecordingActuator(),
        policy=FakePolicy(), clock=clock,
    )  # fmt: skip
    log = McapLog(path, vehicle=VEHICLE, camera_profile="sim", commands=commands, **log_options)
    log(loop.tick())  # before the route: not recorded
    log.start_route(label)
    for _ in range(ticks):
        camera.capture()
        log(loop.tick())
        clock.advance_s(1 / 30)
    log.close()
    return path


def test_sim_recordings_at_every_lighting_through_real_servers(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    paths = [record_sim(tmp_path / f"{lighting}.mcap", lighting) for lighting in LIGHTING_PRESETS]
    out = tmp_path / "judged"
    argv = ["judge", *map(str, paths), "--advisor", ORACLE, "--advisor", VISION, "--every", "3"]
    assert main([*argv, "--out", str(out), "--timeout", "20"]) == 0
    printed = capsys.readouterr().out
    for lighting in LIGHTING_PRESETS:  # a row per recording, a column per advisor
        assert f"| {lighting}.mcap | {-(-TICKS // 3)}/{-(-TICKS // 3)} (100%) |" in printed
    results = json.loads((out / "results.json").read_text())
    oracle, vision = results["advisors"]
    per_recording = -(-TICKS // 3)
    assert oracle["frames"] == vision["frames"] == per_recording * len(LIGHTING_PRESETS)
    assert oracle["agreement"] == 1.0 and oracle["no_direction"] == 0  # it reads the labels
    for score in (oracle, vision):
        assert sum(score["confusion"].values()) == score["frames"]
        assert score["timeouts"] == 0 and 0 < score["latency_p50_s"] <= score["latency_p90_s"]
    wrong = vision["frames"] - vision["agreed"]
    assert (out / "wrong-2-vision.png").exists() == (wrong > 0)
    assert not (out / "wrong-1-oracle.png").exists()


def test_route_labels_and_answers_without_a_direction(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dataset = tmp_path / "routes"
    rng = np.random.default_rng(0)
    for route_id, label in (("a", Command.LEFT), ("b", Command.RIGHT)):
        with RouteWriter(dataset, route_id, label=label, source="car", camera_profile="sim") as w:
            for i in range(4):
                w.add(rng.integers(0, 255, (160, 320, 3), dtype=np.uint8), i + 1, 0.0, 0.5)
    teleop = record_off_sim(tmp_path / "teleop.mcap", "teleop", Command.RIGHT)
    out = tmp_path / "judged"
    argv = ["judge", str(dataset), str(teleop), "--advisor", ORACLE, "--every", "1"]
    assert main([*argv, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "routes (route)" in printed and "teleop.mcap (teleop)" in printed
    (oracle,) = json.loads((out / "results.json").read_text())["advisors"]
    # Without the simulator's meta the oracle has nothing to read: no direction, all wrong.
    assert oracle["frames"] == 14 and oracle["no_direction"] == 14 and oracle["agreed"] == 0
    assert oracle["confusion"] == {"LEFT->none": 4, "RIGHT->none": 10}
    sheet = Image.open(out / "wrong-1-oracle.png")
    assert sheet.size == (6 * 240, 3 * (120 + 28))  # 14 tiles in rows of 6


def test_labels_come_from_the_oracle_or_the_operator_never_the_policy(tmp_path: Path) -> None:
    teleop = read_recording(record_off_sim(tmp_path / "t.mcap", "teleop", Command.LEFT))
    assert teleop.labels == "teleop" and {f.label for f in teleop.frames} == {Command.LEFT}
    assert len(teleop.frames) == 6  # the tick before the route is not there
    with pytest.raises(RecordingError, match="has no labels"):
        read_recording(record_off_sim(tmp_path / "p.mcap", "policy"))
    sim = read_recording(record_sim(tmp_path / "s.mcap", "normal", ticks=3))
    assert sim.labels == "oracle" and all(f.meta and "oracle" in f.meta for f in sim.frames)


def test_bad_recordings_and_flags_are_one_clear_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(b"\x89MCAP0\r\n not really")
    assert main(["judge", str(corrupt)]) == 2
    line = capsys.readouterr().out.strip()
    assert line.startswith(f"codriver-car judge: error: {corrupt}: cannot read it as MCAP")
    assert main(["judge", str(tmp_path / "nothing.txt")]) == 2
    assert "not an .mcap file or a dataset folder" in capsys.readouterr().out
    assert main(["judge", str(corrupt), "--every", "0"]) == 2
    assert "--every and --max-frames must be >= 1" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["judge", str(corrupt), "--advisor", "name="])
    teleop = str(record_off_sim(tmp_path / "t.mcap", "teleop"))
    assert main(["judge", teleop, "--advisor", "typo=--backend visoin"]) == 2
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("codriver-car judge: error: codriver-server exited at start (code 2)")
    assert "invalid choice: 'visoin'" in line


def test_advisor_specs() -> None:
    assert parse_advisor("cot=--backend openai --prompt cot") == AdvisorSpec(
        "cot", ("--backend", "openai", "--prompt", "cot")
    )
    assert parse_advisor("--backend vision") == AdvisorSpec(
        "--backend vision", ("--backend", "vision")
    )
    assert parse_advisor("--context 'a=b'").name == "--context 'a=b'"  # '=' inside the flags


class SilentLink(FakeLink):
    advisor_present = True


def test_an_answer_that_never_comes_is_a_timeout_without_direction() -> None:
    now = [0.0]

    def clock_s() -> float:
        now[0] += 0.5
        return now[0]

    link = SilentLink()
    asker = Asker(link, timeout_s=2.0, clock_s=clock_s)
    jpeg = encode_jpeg(np.zeros((16, 32, 3), np.uint8), 90)
    verdict = asker.ask(RecordedFrame("r", 0, 1, jpeg, Command.LEFT, None), None)
    assert verdict.answer is None and verdict.latency_s is None and not verdict.right
    assert [job.seq for job in link.frames] == [1]


def test_an_advisor_that_dies_stops_the_judging_at_once() -> None:
    asker = Asker(SilentLink(), timeout_s=60.0, alive=lambda: False)
    jpeg = encode_jpeg(np.zeros((16, 32, 3), np.uint8), 90)
    with pytest.raises(CodriverError, match="the advisor went away at frame 0 of r"):
        asker.ask(RecordedFrame("r", 0, 1, jpeg, Command.LEFT, None), None)


def test_a_recording_cut_short_is_read_up_to_the_cut(tmp_path: Path) -> None:
    # a queue longer than the drive: a writer starved by a loaded machine drops no tick
    path = record_off_sim(
        tmp_path / "cut.mcap", "teleop", ticks=60, chunk_bytes=4096, queue_ticks=120
    )
    whole = read_recording(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])  # a crash: no summary, no footer
    cut = read_recording(path)
    assert 0 < len(cut.frames) < len(whole.frames) == 60
    assert cut.labels == "teleop" and [f.t_capture_ns for f in cut.frames] == [
        f.t_capture_ns for f in whole.frames[: len(cut.frames)]
    ]
    path.write_bytes(data[:40])  # the header only
    with pytest.raises(RecordingError, match="not a codriver recording"):
        read_recording(path)
