"""Cameras: something that hands the control loop its newest frame, stamped at capture.

The loop never waits for a camera: `latest()` returns at once. A camera that stops delivering
shows up as a newest frame that grows old, which the watchdog judges on the loop's clock.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np

from shared import Clock, CodriverError, MonotonicClock

log = logging.getLogger(__name__)


class CameraError(CodriverError):
    """A camera source cannot be opened; the message names the source."""


@dataclass(frozen=True, slots=True)
class CameraFrame:
    image_rgb: np.ndarray  # (H, W, 3) uint8 RGB
    t_capture_ns: int  # the car's clock when the frame was captured
    index: int  # counts frames from this camera, from 0
    meta: dict[str, Any] | None = None  # simulation only: ground truth for the oracle advisor


class Camera(Protocol):
    def latest(self) -> CameraFrame | None:
        """The newest frame, or None before the first one; never blocks."""
        ...

    def close(self) -> None: ...


# A driver timestamp older than this at grab time is not believed (a clock of another base).
MAX_DRIVER_LAG_NS = 1_000_000_000


class Capture(Protocol):
    """The part of cv2.VideoCapture a camera uses (tests pass a fake)."""

    def isOpened(self) -> bool: ...
    def grab(self) -> bool: ...
    def retrieve(self) -> tuple[bool, Any]: ...
    def get(self, prop_id: int) -> float: ...
    def set(self, prop_id: int, value: float) -> bool: ...
    def getBackendName(self) -> str: ...
    def release(self) -> None: ...


def parse_source(source: str) -> int | str:
    """'0' -> device index 0; anything else (a file, an rtsp:// or http:// URL) as is."""
    return int(source) if source.isdigit() else source


class OpenCVCamera:
    """Reads an OpenCV source on a background thread, keeping only the newest frame.

    A video file is read at its own frame rate (as a live camera would deliver it) and stops
    at its end; a device or stream that fails to read is retried, and counted.

    Capture time is as near to the exposure as OpenCV lets us see it: a V4L2 device's own
    buffer timestamp (the kernel's CLOCK_MONOTONIC, the base of MonotonicClock) where it is
    there and plausible, otherwise the clock read right after `grab()` returned, before the
    frame is decoded; a device keeps a one-frame buffer, so no queue of old frames builds up.
    What remains is in docs/car.md ("Cameras").
    """

    RETRY_S = 0.05

    def __init__(
        self,
        source: str,
        clock: Clock,
        *,
        open_capture: Callable[[int | str], Capture] | None = None,
    ) -> None:
        self.source = source
        self._clock = clock
        target = parse_source(source)
        self._capture = (open_capture or cv2.VideoCapture)(target)
        if not self._capture.isOpened():
            self._capture.release()
            raise CameraError(f"cannot open camera source {source!r}")
        self._is_file = isinstance(target, str) and Path(target).is_file()
        is_device = isinstance(target, int)
        if is_device:
            self._capture.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        self._driver_stamps = (
            is_device
            and isinstance(clock, MonotonicClock)
            and self._capture.getBackendName() == "V4L2"
        )
        self.driver_stamped = 0  # frames stamped with the driver's own timestamp
        fps = self._capture.get(cv2.CAP_PROP_FPS) if self._is_file else 0.0
        self._file_period_s = 1.0 / fps if fps and fps > 0 else 1.0 / 30.0
        self._lock = threading.Lock()
        self._latest: CameraFrame | None = None
        self._stop = threading.Event()
        self.frames_captured = 0
        self.read_failures = 0
        self.ended = False  # a file source reached its end
        self._thread = threading.Thread(target=self._read_forever, name="camera", daemon=True)
        self._thread.start()

    def latest(self) -> CameraFrame | None:
        with self._lock:
            return self._latest

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._capture.release()

    def _read_forever(self) -> None:
        next_s = time.monotonic()
        while not self._stop.is_set():
            ok = self._capture.grab()
            t_capture_ns = self._driver_stamp_ns() or self._clock.now_ns()
            bgr = self._capture.retrieve()[1] if ok else None  # decoding happens here
            if bgr is None:
                if self._is_file:
                    self.ended = True
                    log.info(
                        "camera source %s ended after %d frames", self.source, self.frames_captured
                    )
                    return
                if self.read_failures == 0:
                    log.warning("camera source %s failed to read; retrying", self.source)
                self.read_failures += 1
                self._stop.wait(self.RETRY_S)
                continue
            frame = CameraFrame(
                cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), t_capture_ns, self.frames_captured
            )
            with self._lock:
                self._latest = frame
            self.frames_captured += 1
            if self._is_file:
                next_s += self._file_period_s
                self._stop.wait(max(0.0, next_s - time.monotonic()))

    def _driver_stamp_ns(self) -> int | None:
        """The driver's timestamp of the frame just grabbed, if it can be believed."""
        if not self._driver_stamps:
            return None
        stamp_ns = round(self._capture.get(cv2.CAP_PROP_POS_MSEC) * 1e6)
        lag_ns = self._clock.now_ns() - stamp_ns
        if not 0 <= lag_ns <= MAX_DRIVER_LAG_NS:
            return None
        self.driver_stamped += 1
        return stamp_ns
