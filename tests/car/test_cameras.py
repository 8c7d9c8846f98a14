"""OpenCV camera: keeps only the newest frame, stamps at capture, a stall shows, a missing
source is one clear error."""

from __future__ import annotations

import threading
from pathlib import Path

import cv2
import numpy as np
import pytest

from phone_side.car.cameras import CameraError, OpenCVCamera, parse_source
from phone_side.car.watchdog import Watchdog
from shared import ManualClock, MonotonicClock
from tests.conftest import wait_until


class FakeCapture:
    """Delivers numbered frames as fast as asked until `stall` is set, then blocks like a
    camera that stopped sending."""

    def __init__(self) -> None:
        self.count = 0
        self.stall = threading.Event()
        self.released = False

    def isOpened(self) -> bool:
        return True

    def grab(self) -> bool:
        if self.stall.is_set():
            self.stall.wait(0.05)
            return False
        self.count += 1
        return True

    def retrieve(self) -> tuple[bool, np.ndarray | None]:
        return True, np.full((4, 6, 3), self.count % 256, dtype=np.uint8)

    def get(self, prop_id: int) -> float:
        return 0.0

    def set(self, prop_id: int, value: float) -> bool:
        return True

    def getBackendName(self) -> str:
        return "FAKE"

    def release(self) -> None:
        self.released = True


def test_parse_source() -> None:
    assert parse_source("0") == 0
    assert parse_source("rtsp://10.0.0.2/cam") == "rtsp://10.0.0.2/cam"


def test_newest_frame_only_and_stall_detected() -> None:
    capture = FakeCapture()
    clock = MonotonicClock()
    camera = OpenCVCamera("7", clock, open_capture=lambda source: capture)
    watchdog = Watchdog(max_missed_deadlines=5, camera_stall_s=0.2)
    try:
        assert wait_until(lambda: camera.frames_captured > 50)
        first = camera.latest()
        assert first is not None

        def moved_on() -> bool:
            frame = camera.latest()
            return frame is not None and frame.index > first.index + 10

        assert wait_until(moved_on)
        frame = camera.latest()
        assert frame is not None and frame.image_rgb.shape == (4, 6, 3)
        assert 0 <= clock.now_ns() - frame.t_capture_ns < 1_000_000_000
        watchdog.note_camera(clock.now_ns(), frame.t_capture_ns)
        assert not watchdog.stopped
        capture.stall.set()
        assert wait_until(lambda: camera.read_failures > 0)
        stalled_at = camera.latest()
        assert stalled_at is not None

        def judged_stalled() -> bool:
            watchdog.note_camera(clock.now_ns(), stalled_at.t_capture_ns)
            return watchdog.stopped

        assert wait_until(judged_stalled, timeout_s=2.0)
        assert watchdog.reasons == ("camera_stall",)
        assert camera.latest() is stalled_at  # no frame since the stall
    finally:
        camera.close()
    assert capture.released


def test_video_file_is_read_at_its_rate_and_ends(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 50.0, (64, 48))
    for i in range(10):
        writer.write(np.full((48, 64, 3), i * 20, dtype=np.uint8))
    writer.release()
    camera = OpenCVCamera(str(path), MonotonicClock())
    try:
        assert wait_until(lambda: camera.ended, timeout_s=5.0)
        frame = camera.latest()
        assert frame is not None and frame.index == 9 and frame.image_rgb.shape == (48, 64, 3)
    finally:
        camera.close()


def test_missing_camera_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(CameraError, match="cannot open camera source"):
        OpenCVCamera(str(tmp_path / "no-such-camera.mp4"), MonotonicClock())


class SlowDecodeCapture(FakeCapture):
    """Decoding (`retrieve`) takes 30 ms on the injected clock; a V4L2 one reports the
    driver's buffer timestamp `driver_lag_ms` before the grab returned."""

    def __init__(self, clock: ManualClock | MonotonicClock, driver_lag_ms: float | None) -> None:
        super().__init__()
        self.clock = clock
        self.driver_lag_ms = driver_lag_ms
        self.grab_ns: list[int] = []

    def grab(self) -> bool:
        if self.count >= 3:
            self.stall.wait(0.05)
            return False
        self.grab_ns.append(self.clock.now_ns())
        return super().grab()

    def retrieve(self) -> tuple[bool, np.ndarray | None]:
        if isinstance(self.clock, ManualClock):
            self.clock.advance_s(0.03)
        return super().retrieve()

    def get(self, prop_id: int) -> float:
        if prop_id == cv2.CAP_PROP_POS_MSEC and self.driver_lag_ms is not None:
            return self.grab_ns[-1] / 1e6 - self.driver_lag_ms
        return 0.0

    def getBackendName(self) -> str:
        return "V4L2" if self.driver_lag_ms is not None else "FAKE"


def test_capture_time_is_taken_before_decoding() -> None:
    clock = ManualClock(1_000_000_000)
    capture = SlowDecodeCapture(clock, driver_lag_ms=None)
    camera = OpenCVCamera("0", clock, open_capture=lambda source: capture)
    try:
        assert wait_until(lambda: camera.frames_captured == 3)
        frame = camera.latest()
        assert frame is not None
        assert frame.t_capture_ns == capture.grab_ns[-1]  # not 30 ms later, after decoding
    finally:
        camera.close()


@pytest.mark.parametrize(("lag_ms", "believed"), [(20.0, True), (5000.0, False), (-50.0, False)])
def test_a_v4l2_drivers_own_timestamp_is_used_when_plausible(lag_ms: float, believed: bool) -> None:
    clock = MonotonicClock()
    capture = SlowDecodeCapture(clock, driver_lag_ms=lag_ms)
    camera = OpenCVCamera("0", clock, open_capture=lambda source: capture)
    try:
        assert wait_until(lambda: camera.frames_captured == 3)
        frame = camera.latest()
        assert frame is not None
        grabbed_ns = capture.grab_ns[-1]
        if believed:
            assert frame.t_capture_ns == pytest.approx(grabbed_ns - lag_ms * 1e6, abs=1e3)
            assert camera.driver_stamped == 3
        else:
            assert grabbed_ns <= frame.t_capture_ns <= grabbed_ns + 50_000_000
            assert camera.driver_stamped == 0
    finally:
        camera.close()
