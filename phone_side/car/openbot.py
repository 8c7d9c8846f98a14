"""OpenBot boards over serial (design brief section 7): the protocol and the body mappings.

Serial 115200 8N1, ASCII lines ending in `\\n`:
- car -> board: `c<left>,<right>` motor command (each -255..255), `h<ms>` heartbeat timeout
  (sent every `heartbeat_every_s` while the control loop is alive; the board stops when it
  hears nothing for `<ms>`), `f` asks for the robot type and features.
- board -> car: `v<volts>...`, `w<rpmL>,<rpmR>`, `f<features>` and others; parsed and logged.

All serial I/O runs on two background threads, so `apply` only stores the newest command.
The heartbeat is the board's proof that the loop lives, so the writer sends it only while
`apply` was called within `live_within_s`: a loop that hangs stops the heartbeat, and the
firmware's own timeout stops the motors even if this process can do nothing more. `halt`
(from any thread) commands a standstill without proving anything. The mappings are documented
in docs/car.md.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any, Literal

log = logging.getLogger(__name__)

Body = Literal["rc", "differential"]
BODIES: tuple[Body, ...] = ("rc", "differential")
MAX_PWM = 255
BAUD_RATE = 115200


def rc_car_mapping(steering: float, throttle: float) -> tuple[int, int]:
    """RC-car body: the firmware reads throttle from (l + r) and steering from (l - r).

    l = 127.5 (t + s) and r = 127.5 (t - s) give t = (l + r) / 255 and s = (l - r) / 255, each
    over its full range, and never exceed 255. The firmware goes neutral when either side is
    exactly 0, so a moving command never sends a 0 side (it becomes 1).
    """
    s, t = _clamp(steering, -1.0, 1.0), _clamp(throttle, 0.0, 1.0)
    left, right = round(127.5 * (t + s)), round(127.5 * (t - s))
    if left + right <= 0:  # no forward drive left after rounding: neutral
        return 0, 0
    return left or 1, right or 1


def differential_mapping(steering: float, throttle: float) -> tuple[int, int]:
    """Differential drive: l = 255 t (1 + s) / (1 + |s|), r = 255 t (1 - s) / (1 + |s|).

    Straight at full throttle is (255, 255); full steering pivots on the inner wheel; zero
    throttle is always a standstill (it never spins in place).
    """
    s, t = _clamp(steering, -1.0, 1.0), _clamp(throttle, 0.0, 1.0)
    scale = MAX_PWM * t / (1.0 + abs(s))
    return round(scale * (1.0 + s)), round(scale * (1.0 - s))


MAPPINGS = {"rc": rc_car_mapping, "differential": differential_mapping}


def _clamp(value: float, low: float, high: float) -> float:
    return min(high, max(low, value))


class BoardState:
    """What the board last told us; written by the reader thread, read by anyone."""

    def __init__(self) -> None:
        self.voltage_v: float | None = None
        self.wheel_rpm: tuple[float, float] | None = None
        self.features: str | None = None
        self.lines = 0
        self.unparsed = 0

    def parse(self, line: str) -> None:
        self.lines += 1
        head, body = line[:1], line[1:]
        try:
            if head == "v":
                self.voltage_v = float(body.split(",")[0])
                log.debug("board voltage %.2f V", self.voltage_v)
            elif head == "w":
                left, right = body.split(",")[:2]
                self.wheel_rpm = (float(left), float(right))
                log.debug("board wheel rpm %s", self.wheel_rpm)
            elif head == "f":
                self.features = body
                log.info("board features: %s", body)
            else:
                log.debug("board: %s", line)
        except ValueError:
            self.unparsed += 1
            log.debug("board line not understood: %r", line)


class OpenBotActuator:
    """Drives an OpenBot board; `port` is a pyserial-like object (see `open_serial`)."""

    def __init__(
        self,
        port: Any,
        *,
        body: Body = "rc",
        heartbeat_ms: int = 750,
        heartbeat_every_s: float = 0.25,
        live_within_s: float = 0.2,
    ) -> None:
        if body not in BODIES:
            raise ValueError(f"body must be one of {BODIES}, got {body!r}")
        if live_within_s <= 0:
            raise ValueError("live_within_s must be > 0")
        self._port = port
        self._mapping = MAPPINGS[body]
        self._heartbeat = f"h{heartbeat_ms}\n".encode()
        self._heartbeat_every_s = heartbeat_every_s
        self._live_within_s = live_within_s
        self._last_apply_s: float | None = None  # monotonic; None until the loop's first apply
        self.heartbeats_withheld = 0
        self._beating = True
        self.board = BoardState()
        self._lock = threading.Lock()
        self._wanted: tuple[int, int] = (0, 0)
        self._sent: tuple[int, int] | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self.lines_sent = 0
        self.write_errors = 0
        self._write(b"f\n")
        self._write(self._heartbeat)
        self._writer = threading.Thread(target=self._write_forever, name="openbot-tx", daemon=True)
        self._reader = threading.Thread(target=self._read_forever, name="openbot-rx", daemon=True)
        self._writer.start()
        self._reader.start()

    def apply(self, steering: float, throttle: float) -> None:
        """The loop's command; calling it is also what keeps the heartbeat going."""
        self._command(self._mapping(steering, throttle))
        self._last_apply_s = time.monotonic()

    def halt(self) -> None:
        """Stand still now (any thread); unlike `apply`, this keeps no heartbeat alive."""
        self._command((0, 0))

    def _command(self, wanted: tuple[int, int]) -> None:
        with self._lock:
            changed = wanted != self._wanted
            self._wanted = wanted
        if changed:
            self._wake.set()

    def close(self) -> None:
        """Stop the motors (`c0,0`), stop the threads, close the port."""
        self._stop.set()
        self._wake.set()
        self._writer.join(timeout=2.0)
        self._write(b"c0,0\n")
        self._reader.join(timeout=2.0)
        self._port.close()

    def _write_forever(self) -> None:
        next_heartbeat_s = time.monotonic() + self._heartbeat_every_s
        while not self._stop.is_set():
            self._wake.wait(max(0.0, next_heartbeat_s - time.monotonic()))
            self._wake.clear()
            if self._stop.is_set():
                return
            with self._lock:
                wanted = self._wanted
            if wanted != self._sent:
                self._write(f"c{wanted[0]},{wanted[1]}\n".encode())
                self._sent = wanted
            now_s = time.monotonic()
            if now_s >= next_heartbeat_s:  # on its own schedule, however busy the commands
                alive = self._loop_alive(now_s)
                if alive:
                    self._write(self._heartbeat)
                else:
                    self.heartbeats_withheld += 1
                if alive != self._beating:
                    self._beating = alive
                    if alive:
                        log.info("control loop applying again: heartbeat resumed")
                    else:
                        log.warning("control loop silent: heartbeat withheld, the board stops")
                next_heartbeat_s = max(next_heartbeat_s + self._heartbeat_every_s, now_s)

    def _loop_alive(self, now_s: float) -> bool:
        last = self._last_apply_s
        return last is not None and now_s - last <= self._live_within_s

    def _write(self, line: bytes) -> None:
        try:
            self._port.write(line)
            self.lines_sent += 1
        except OSError as err:  # serial.SerialException is an OSError
            if self.write_errors == 0:
                log.error("serial write failed: %s", err)
            self.write_errors += 1

    def _read_forever(self) -> None:
        while not self._stop.is_set():
            try:
                raw = self._port.readline()
            except OSError as err:
                log.error("serial read failed: %s", err)
                return
            line = raw.decode("ascii", errors="replace").strip()
            if line:
                self.board.parse(line)


def open_serial(path: str, *, timeout_s: float = 0.1) -> Any:
    """Open `path` at 115200 8N1 (pyserial imported here: only the real car needs it)."""
    import serial

    return serial.Serial(
        path,
        baudrate=BAUD_RATE,
        bytesize=serial.EIGHTBITS,
        parity=serial.PARITY_NONE,
        stopbits=serial.STOPBITS_ONE,
        timeout=timeout_s,
        write_timeout=timeout_s,
    )
