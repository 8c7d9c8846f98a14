"""Keyboard teleop through a fake input stream, driving the control loop and the recorder."""

from __future__ import annotations

import threading
from pathlib import Path

from phone_side.car.control_loop import ControlLoop
from phone_side.car.dataset import load_dataset
from phone_side.car.recorder import Recorder
from phone_side.car.settings import DriveSettings
from phone_side.car.teleop import Teleop, TeleopPolicy, read_keys_forever
from shared import Command, ManualClock, Mode
from tests.car.helpers import VEHICLE, FakeCamera, RecordingActuator


class FakeKeys:
    """Hands out a script of key chunks, one per read; when it runs out, sets `done`."""

    def __init__(self, chunks: list[str], done: threading.Event | None = None) -> None:
        self.chunks = list(chunks)
        self.done = done or threading.Event()

    def read_keys(self, timeout_s: float) -> str:
        if not self.chunks:
            self.done.set()
            return ""
        return self.chunks.pop(0)


def test_keys_move_the_state() -> None:
    teleop = Teleop()
    for key in "wwwdd3":
        teleop.handle(key)
    action = teleop.action()
    assert (action.steering, action.throttle, action.command) == (0.4, 0.3, Command.RIGHT)
    teleop.handle(" ")
    assert (teleop.steering, teleop.throttle) == (0.0, 0.0)
    for _ in range(20):
        teleop.handle("w")
        teleop.handle("a")
    assert (teleop.steering, teleop.throttle) == (-1.0, 1.0)
    assert teleop.handle("r") == "record" and teleop.handle("q") == "quit" and teleop.quit
    assert teleop.handle("x") is None


def test_teleop_drives_the_loop_and_records_a_labelled_route(tmp_path: Path) -> None:
    clock = ManualClock(1_000_000_000)
    camera = FakeCamera(clock)
    actuator = RecordingActuator()
    teleop = Teleop()
    recorder = Recorder(tmp_path, camera_profile="sim")
    loop = ControlLoop(
        DriveSettings(),
        vehicle=VEHICLE,
        camera=camera,
        actuator=actuator,
        policy=TeleopPolicy(teleop),
        clock=clock,
    )
    events: list[str] = []

    def on_event(event: str) -> None:
        events.append(event)
        if event == "record":
            if recorder.recording:
                recorder.stop_route()
            else:
                recorder.start_route(teleop.label)

    stop = threading.Event()
    read_keys_forever(FakeKeys(["1", "ww", "d", "r"], stop), teleop, stop, on_event, poll_s=0.0)
    for _ in range(5):
        camera.capture()
        report = loop.tick()
        recorder(report)
        clock.advance_s(1 / 30)
    assert report.decision.mode is Mode.FALLBACK
    assert actuator.applied[-1] == (0.2, 0.2)
    on_event("record")
    recorder.close()
    (route,) = load_dataset(tmp_path).routes
    assert route.label is Command.LEFT and len(route.frames) == 5
    assert route.frames[0].steering == 0.2 and route.frames[0].throttle == 0.2


def test_reader_stops_on_quit() -> None:
    teleop = Teleop()
    events: list[str] = []
    read_keys_forever(FakeKeys(["wq", "w"]), teleop, threading.Event(), events.append, poll_s=0.0)
    assert events == ["quit"] and teleop.throttle == 0.1
