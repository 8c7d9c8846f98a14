"""OpenBot: the body mappings, and the serial protocol against a fake board on a pty pair."""

from __future__ import annotations

import itertools
import os
import re
import select
import threading
import time
from collections.abc import Iterator

import pytest
import serial
from hypothesis import given
from hypothesis import strategies as st

from phone_side.car.control_loop import ControlLoop
from phone_side.car.openbot import (
    OpenBotActuator,
    differential_mapping,
    open_serial,
    rc_car_mapping,
)
from phone_side.car.settings import DriveSettings
from shared import MonotonicClock
from tests.car.helpers import HangingPolicy, LiveCamera
from tests.conftest import wait_until

LINE = re.compile(rb"^(c(-?\d{1,3}),(-?\d{1,3})|h(\d+)|f)$")

steerings = st.floats(-1.0, 1.0)
throttles = st.floats(0.0, 1.0)


@given(steerings, throttles)
def test_rc_mapping_recovers_throttle_and_steering(steering: float, throttle: float) -> None:
    left, right = rc_car_mapping(steering, throttle)
    assert -255 <= left <= 255 and -255 <= right <= 255
    if (left, right) == (0, 0):  # neutral: only when there is no forward drive
        assert round(127.5 * throttle * 2) <= 1
        return
    assert left != 0 and right != 0  # the firmware would go neutral on a 0 side
    assert (left + right) / 255 == pytest.approx(throttle, abs=2 / 255)
    assert (left - right) / 255 == pytest.approx(steering, abs=2 / 255)


@given(steerings, throttles)
def test_differential_mapping(steering: float, throttle: float) -> None:
    left, right = differential_mapping(steering, throttle)
    assert 0 <= left <= 255 and 0 <= right <= 255
    if throttle == 0:
        assert (left, right) == (0, 0)
    if steering > 0.01 and throttle > 0.1:
        assert left > right  # positive steering turns right: the left wheel runs faster


def test_mapping_examples() -> None:
    assert rc_car_mapping(0.0, 1.0) == (128, 128)
    assert rc_car_mapping(0.0, 0.0) == (0, 0)
    assert rc_car_mapping(0.5, 0.5) == (128, 1)  # would be (128, 0): neutral; nudged to 1
    assert differential_mapping(0.0, 1.0) == (255, 255)
    assert differential_mapping(1.0, 1.0) == (255, 0)


class FakeBoard:
    """The firmware's side of the pty: checks every line, answers `f`, reports v and w, and,
    like the firmware, stops its motors when no heartbeat came within the last `h<ms>`."""

    def __init__(self, master_fd: int) -> None:
        self.fd = master_fd
        self.lines: list[tuple[float, bytes]] = []
        self.bad: list[bytes] = []
        self.motors = (0, 0)
        self.timed_out = 0
        self._timeout_s: float | None = None
        self._last_beat_s = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        buffer = b""
        next_report_s = time.monotonic()
        while not self._stop.is_set():
            ready, _, _ = select.select([self.fd], [], [], 0.02)
            if ready:
                buffer += os.read(self.fd, 1024)
                *complete, buffer = buffer.split(b"\n")
                for line in complete:
                    self._check(line)
            if time.monotonic() >= next_report_s:
                os.write(self.fd, b"v7.42\nw120,-118\nsome debug text\n")
                next_report_s += 0.1
            timeout_s = self._timeout_s
            late = timeout_s is not None and time.monotonic() - self._last_beat_s > timeout_s
            if late and self.motors != (0, 0):
                self.motors = (0, 0)
                self.timed_out += 1

    def _check(self, line: bytes) -> None:
        self.lines.append((time.monotonic(), line))
        match = LINE.match(line)
        if match is None:
            self.bad.append(line)
            return
        if match.group(2) is not None:
            left, right = int(match.group(2)), int(match.group(3))
            if not (-255 <= left <= 255 and -255 <= right <= 255):
                self.bad.append(line)
            self.motors = (left, right)
        if match.group(4) is not None:
            self._timeout_s = int(match.group(4)) / 1000
            self._last_beat_s = time.monotonic()
        if line == b"f":
            os.write(self.fd, b"fRC_CAR:v:w:\n")

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def sent(self, prefix: bytes) -> list[bytes]:
        return [line for _, line in self.lines if line.startswith(prefix)]


@pytest.fixture
def board_and_port() -> Iterator[tuple[FakeBoard, serial.Serial]]:
    master, slave = os.openpty()
    board = FakeBoard(master)
    port = open_serial(os.ttyname(slave))
    try:
        yield board, port
    finally:
        board.stop()
        os.close(slave)
        os.close(master)


def test_protocol_against_fake_board(board_and_port: tuple[FakeBoard, serial.Serial]) -> None:
    board, port = board_and_port
    actuator = OpenBotActuator(port, body="rc", heartbeat_ms=750, heartbeat_every_s=0.1)
    try:
        for step in range(20):  # 20 commands at ~50 Hz
            actuator.apply(0.2, 0.5 + step * 0.01)
            time.sleep(0.02)
        assert wait_until(lambda: actuator.board.features == "RC_CAR:v:w:", timeout_s=3.0)
        assert wait_until(lambda: actuator.board.voltage_v == pytest.approx(7.42), timeout_s=3.0)
        assert actuator.board.wheel_rpm == (120.0, -118.0)
        assert wait_until(lambda: len(board.sent(b"h")) >= 4, timeout_s=3.0)
    finally:
        actuator.close()
    assert wait_until(lambda: board.sent(b"c")[-1:] == [b"c0,0"], timeout_s=2.0)
    assert board.bad == []
    assert [line for _, line in board.lines[:2]] == [b"f", b"h750"]
    commands = board.sent(b"c")
    assert len(commands) >= 5
    assert b"c" + b",".join(str(v).encode() for v in rc_car_mapping(0.2, 0.69)) in commands
    # The heartbeat keeps its period even while commands stream at 50 Hz.
    beats = [t for t, line in board.lines if line == b"h750"]
    gaps = [b - a for a, b in itertools.pairwise(beats)]
    assert max(gaps) < 0.35


def beats_after(board: FakeBoard, t_s: float) -> list[float]:
    return [t for t, line in board.lines if line.startswith(b"h") and t > t_s]


def test_heartbeat_stops_when_the_loop_stops_applying(
    board_and_port: tuple[FakeBoard, serial.Serial],
) -> None:
    board, port = board_and_port
    actuator = OpenBotActuator(
        port, body="rc", heartbeat_ms=300, heartbeat_every_s=0.05, live_within_s=0.1
    )
    try:
        for _ in range(15):  # the loop at 50 Hz
            actuator.apply(0.0, 0.6)
            time.sleep(0.02)
        assert wait_until(lambda: board.motors != (0, 0), timeout_s=2.0)
        last_apply_s = time.monotonic()
        # The loop goes silent: the board stops by its own timeout, no c0,0 was sent.
        assert wait_until(lambda: board.timed_out == 1, timeout_s=3.0)
        assert board.sent(b"c")[-1] != b"c0,0"
        assert beats_after(board, last_apply_s + 0.1 + 0.05 + 0.02) == []
        assert actuator.heartbeats_withheld > 0
        resumed_s = time.monotonic()
        for _ in range(10):  # the loop comes back: heartbeats and the command resume
            actuator.apply(0.0, 0.6)
            time.sleep(0.02)
        assert beats_after(board, resumed_s)
    finally:
        actuator.close()


def test_a_hung_tick_stops_the_board(board_and_port: tuple[FakeBoard, serial.Serial]) -> None:
    """The control loop on the pty board: a tick that hangs stops the heartbeat and the
    motors while it is still stuck."""
    board, port = board_and_port
    actuator = OpenBotActuator(port, body="rc", heartbeat_ms=300, heartbeat_every_s=0.05)
    clock = MonotonicClock()
    policy = HangingPolicy(hang_at=20)
    loop = ControlLoop(
        DriveSettings(rate_hz=50.0, max_missed_deadlines=5),
        vehicle="car-1",
        camera=LiveCamera(clock),
        actuator=actuator,
        policy=policy,
        clock=clock,
    )
    runner = threading.Thread(target=loop.run, args=(threading.Event(),), kwargs={"max_ticks": 25})
    runner.start()
    try:
        assert policy.hanging.wait(5.0)
        assert wait_until(lambda: board.motors != (0, 0), timeout_s=2.0) or board.timed_out
        hung_s = time.monotonic()
        assert wait_until(lambda: board.motors == (0, 0), timeout_s=2.0)
        time.sleep(0.4)
        assert beats_after(board, hung_s + 0.2 + 0.05 + 0.02) == []
        assert not policy.release.is_set()
    finally:
        policy.release.set()
        runner.join(timeout=5.0)
        actuator.close()
