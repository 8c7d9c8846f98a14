"""`--rerun`: a drive's ticks into an .rrd file, read back with rerun's own reader; the flag;
rerun never imported without it; one line naming the extra when rerun-sdk is missing."""

from __future__ import annotations

import argparse
import itertools
import subprocess
import sys
import threading
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from phone_side.car import rerun_view as rv
from phone_side.car.cameras import CameraFrame
from phone_side.car.control_loop import ControlLoop, Decision, TickReport, TickTimes
from phone_side.car.rerun_view import RerunView, add_rerun_arg, rerun_view
from phone_side.car.settings import DriveSettings
from shared import Clock, CodriverError, Command, ManualClock, Mode
from tests.car.helpers import VEHICLE, FakeLink, FakePolicy, RecordingActuator

TICK_NS = 33_333_333


class PosedCamera:
    """A fresh 32x64 frame each capture, with a simulator's pose 3 cm further on, or none."""

    def __init__(self, clock: Clock, *, posed: bool = True) -> None:
        self.clock = clock
        self.posed = posed
        self._latest: CameraFrame | None = None
        self._index = 0

    def capture(self) -> None:
        meta = {"x_m": 0.03 * self._index, "y_m": 0.1, "scenario": "test", "seed": 0}
        image = np.full((32, 64, 3), self._index % 256, np.uint8)
        self._latest = CameraFrame(
            image, self.clock.now_ns(), self._index, meta if self.posed else None
        )
        self._index += 1

    def latest(self) -> CameraFrame | None:
        return self._latest

    def close(self) -> None:
        pass


def drive(view: Any, ticks: int, *, posed: bool = True) -> list[TickReport]:
    """A control loop with an advisor that answers every frame sent, on a manual clock."""
    clock = ManualClock(1_000_000_000)
    camera = PosedCamera(clock, posed=posed)
    link = FakeLink()
    loop = ControlLoop(
        DriveSettings(), vehicle=VEHICLE, camera=camera, actuator=RecordingActuator(),
        policy=FakePolicy(), clock=clock, link=link,
    )  # fmt: skip
    reports = []
    for tick in range(ticks):
        if tick != 3:  # one tick without a new frame
            camera.capture()
        report = loop.tick()
        reports.append(report)
        view(report)
        for job in link.frames:
            link.answer(job, Command.RIGHT)
        link.frames.clear()
        clock.advance_ns(TICK_NS)
    return reports


def rows(path: Path) -> tuple[Counter[str], Counter[str]]:
    """Rows per entity in an .rrd: on the timeline, and static."""
    from rerun.chunk import RrdReader

    timed: Counter[str] = Counter()
    static: Counter[str] = Counter()
    for chunk in RrdReader(path).stream():
        (static if chunk.is_static else timed)[chunk.entity_path.lstrip("/")] += chunk.num_rows
    return timed, static


def test_a_drive_reads_back_with_every_entity(tmp_path: Path) -> None:
    path = tmp_path / "drive.rrd"
    with RerunView(str(path), name="test drive") as view:
        view.log_map([[(0.0, 0.5), (1.0, 0.5)], [(0.0, -0.5), (1.0, -0.5)]], [(0, 0, 0)] * 2)
        reports = drive(view, 12)
    assert view.dropped == 0 and not view.failed
    timed, static = rows(path)
    frames = sum(r.frame is not None for r in reports)
    answers = [a for r in reports for a in r.answers]
    assert frames == 11 and answers  # the advisor answered, and some ticks use its advice
    assert timed[rv.STEERING] == timed[rv.THROTTLE] == timed[rv.ODOMETER] == 12
    assert timed[rv.AGE] == sum(r.instruction_age_s is not None for r in reports) > 0
    assert timed[rv.CAMERA] == frames
    assert timed[rv.ANSWERS] == len(answers)
    # A segment from each posed frame to the next; the tick without a frame adds none.
    assert timed[rv.PATH] == frames - 1
    modes = [r.decision.mode for r in reports]
    assert timed[rv.MODE] == 1 + sum(a is not b for a, b in itertools.pairwise(modes))
    assert Mode.ADVISED in modes
    assert 1 <= timed[rv.STATUS] <= frames  # the caption, sent when it changes
    assert static[rv.SCENE] == 1


def test_a_car_without_a_pose_gets_no_path(tmp_path: Path) -> None:
    path = tmp_path / "car.rrd"
    with RerunView(str(path)) as view:
        drive(view, 5, posed=False)
    timed, _ = rows(path)
    assert timed[rv.CAMERA] == 4 and timed[rv.STEERING] == 5
    assert rv.PATH not in timed


def test_the_path_breaks_where_the_car_jumps(tmp_path: Path) -> None:
    """A new episode puts the car back at the start: no segment joins the two."""
    decision = Decision(Mode.FALLBACK, 0.0, 0.5, Command.MIDDLE)
    path = tmp_path / "episodes.rrd"
    with RerunView(str(path)) as view:
        for tick, (seed, x_m) in enumerate([(0, 0.0), (0, 0.03), (0, 0.06), (1, 0.0), (1, 0.03)]):
            meta = {"x_m": x_m, "y_m": 0.0, "scenario": "test", "seed": seed}
            frame = CameraFrame(np.zeros((8, 8, 3), np.uint8), tick * TICK_NS, tick, meta)
            view(TickReport(tick * TICK_NS, decision, None, TickTimes(0, 0, 0), frame=frame))
    timed, _ = rows(path)
    assert timed[rv.PATH] == 3  # 0->0.03->0.06, then 0->0.03 of the next episode


def test_the_hook_drops_ticks_rather_than_wait(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    sending, release = threading.Event(), threading.Event()
    view = RerunView(str(tmp_path / "slow.rrd"), max_pending=2, batch_s=0.0)
    send = view._send

    def slow_send(batch: list[TickReport]) -> None:
        sending.set()
        release.wait(5.0)
        send(batch)

    monkeypatch.setattr(view, "_send", slow_send)
    decision = Decision(Mode.STOPPED, 0.0, 0.0, None)
    reports = [TickReport(i * TICK_NS, decision, None, TickTimes(0, 0, 0)) for i in range(10)]
    view(reports[0])
    assert sending.wait(5.0)  # the view's thread is busy with the first tick
    for report in reports[1:]:
        view(report)  # returns at once: two wait, the rest are dropped
    assert view.dropped == 7
    release.set()
    view.close()
    timed, _ = rows(tmp_path / "slow.rrd")
    assert timed[rv.STEERING] == 3


def test_the_flag_spawns_saves_or_connects() -> None:
    car, lab = argparse.ArgumentParser(), argparse.ArgumentParser()
    add_rerun_arg(car)
    add_rerun_arg(lab, per_trial=True)
    url = "rerun+http://10.0.0.5:9876/proxy"
    assert car.parse_args([]).rerun is None
    assert car.parse_args(["--rerun"]).rerun == rv.SPAWN
    assert car.parse_args(["--rerun", "out/drive.rrd"]).rerun == "out/drive.rrd"
    assert car.parse_args(["--rerun", url]).rerun == url
    assert lab.parse_args(["--rerun", "runs/rerun"]).rerun == "runs/rerun"
    for parser, value in ((car, "runs/rerun"), (lab, "one.rrd")):
        with pytest.raises(SystemExit):
            parser.parse_args(["--rerun", value])


def test_without_the_flag_rerun_is_never_imported() -> None:
    script = """
import sys, threading
from phone_side.cli import build_parser
from phone_side.car.rerun_view import rerun_view
parser = build_parser()
for argv in (["drive"], ["demo"], ["eval", "--scenario", "zigzag"]):
    assert getattr(parser.parse_args(argv), "rerun", None) is None
from phone_side.car.control_loop import ControlLoop
from phone_side.car.settings import DriveSettings
from shared import ManualClock
from tests.car.helpers import FakeCamera, FakePolicy, RecordingActuator
clock = ManualClock()
camera = FakeCamera(clock)
camera.capture()
loop = ControlLoop(DriveSettings(), vehicle="car-1", camera=camera,
                   actuator=RecordingActuator(), policy=FakePolicy(), clock=clock)
with rerun_view(None) as view:
    assert view is None
    loop.run(threading.Event(), max_ticks=3, on_tick=view)
loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("rerun", "rerun_bindings"))
assert not loaded, loaded
"""
    root = Path(__file__).resolve().parents[2]
    done = subprocess.run(
        [sys.executable, "-c", script], cwd=root, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr


def test_missing_rerun_sdk_is_one_line_naming_the_extra(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from phone_side.cli import main

    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun now fails, as uninstalled
    with pytest.raises(CodriverError, match=r"pip install -e '\.\[rerun\]'"):
        RerunView(str(tmp_path / "x.rrd"))
    with rerun_view(None) as view:  # no flag: nothing to import
        assert view is None
    argv = ["eval", "--scenario", "zigzag", "--trials", "1", "--rerun", str(tmp_path / "rr")]
    assert main(argv) == 2
    (line,) = capsys.readouterr().out.splitlines()
    assert line == (
        "codriver-car eval: error: --rerun needs rerun-sdk, which is not installed here: "
        "pip install -e '.[rerun]'"
    )
