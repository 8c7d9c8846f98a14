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
from shared import MonotonicClock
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

    def read(self) -> tuple[bool, np.ndarray | None]:
        if self.stall.is_set():
            self.stall.wait(0.05)
            return False, None
        self.count += 1
        return True, np.full((4, 6, 3), self.count % 256, dtype=np.uint8)

    def get(self, prop_id: int) -> float:
        return 0.0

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
