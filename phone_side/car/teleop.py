"""Keyboard teleop: a person drives (and labels routes) through a small input adapter.

Keys: w/s throttle up/down, a/d steer left/right, c centre the steering, space brake (zero
throttle and steering), 1/2/3 choose the route label LEFT/MIDDLE/RIGHT, r start/stop
recording a route, q quit. A `KeySource` yields typed characters; `TerminalKeys` reads a
terminal in cbreak mode, tests pass a fake. Keys are read on their own thread, so the control
loop only reads the teleop state (through `TeleopPolicy`), never the terminal.
"""

from __future__ import annotations

import os
import select
import sys
import termios
import threading
import tty
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Protocol

import numpy as np

from shared import Command

THROTTLE_STEP = 0.1
STEERING_STEP = 0.2
LABEL_KEYS = {"1": Command.LEFT, "2": Command.MIDDLE, "3": Command.RIGHT}
HELP = (
    "keys: w/s throttle, a/d steer, c centre, space brake, 1/2/3 label LEFT/MIDDLE/RIGHT, "
    "r record on/off, q quit"
)


class KeySource(Protocol):
    def read_keys(self, timeout_s: float) -> str:
        """Characters typed so far, waiting at most `timeout_s` for the first; '' if none."""
        ...


class TerminalKeys:
    """Reads single key presses from a terminal (cbreak mode, restored on exit)."""

    def __init__(self, fd: int | None = None) -> None:
        self._fd = sys.stdin.fileno() if fd is None else fd
        self._saved: list[Any] | None = None

    def __enter__(self) -> TerminalKeys:
        if not os.isatty(self._fd):
            raise OSError("keyboard teleop needs a terminal on stdin")
        self._saved = termios.tcgetattr(self._fd)
        tty.setcbreak(self._fd)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._saved is not None:
            termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)

    def read_keys(self, timeout_s: float) -> str:
        ready, _, _ = select.select([self._fd], [], [], timeout_s)
        return os.read(self._fd, 64).decode(errors="ignore") if ready else ""


@dataclass(frozen=True, slots=True)
class TeleopAction:
    steering: float
    throttle: float
    command: Command


class Teleop:
    """The operator's current steering, throttle and route label. Thread-safe."""

    def __init__(self, label: Command = Command.MIDDLE) -> None:
        self._lock = threading.Lock()
        self.steering = 0.0
        self.throttle = 0.0
        self.label = label
        self.quit = False

    def handle(self, key: str) -> str | None:
        """Apply one key; returns 'record' or 'quit' for keys the caller acts on, else None."""
        with self._lock:
            if key == "w":
                self.throttle = min(1.0, round(self.throttle + THROTTLE_STEP, 3))
            elif key == "s":
                self.throttle = max(0.0, round(self.throttle - THROTTLE_STEP, 3))
            elif key == "a":
                self.steering = max(-1.0, round(self.steering - STEERING_STEP, 3))
            elif key == "d":
                self.steering = min(1.0, round(self.steering + STEERING_STEP, 3))
            elif key == "c":
                self.steering = 0.0
            elif key == " ":
                self.steering, self.throttle = 0.0, 0.0
            elif key in LABEL_KEYS:
                self.label = LABEL_KEYS[key]
            elif key == "r":
                return "record"
            elif key == "q":
                self.quit = True
                return "quit"
            return None

    def action(self) -> TeleopAction:
        with self._lock:
            return TeleopAction(self.steering, self.throttle, self.label)


class TeleopPolicy:
    """Lets the control loop drive from the teleop state: the person is the policy."""

    def __init__(self, teleop: Teleop) -> None:
        self.teleop = teleop

    def act(self, image_rgb: np.ndarray, instruction: Command | None) -> TeleopAction:
        return self.teleop.action()


def read_keys_forever(
    source: KeySource,
    teleop: Teleop,
    stop: threading.Event,
    on_event: Callable[[str], None],
    poll_s: float = 0.1,
) -> None:
    """Feed typed keys to `teleop` until `stop` is set or 'q'; events go to `on_event`."""
    while not stop.is_set():
        for key in source.read_keys(poll_s):
            event = teleop.handle(key)
            if event is not None:
                on_event(event)
            if event == "quit":
                return
