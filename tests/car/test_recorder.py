"""The recorder: routes in the dataset format, never blocking, and crash-safe to about a second."""

from __future__ import annotations

import csv
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

from phone_side.car.cameras import CameraFrame
from phone_side.car.dataset import load_dataset
from phone_side.car.recorder import Recorder
from shared import Command


def frame(index: int) -> CameraFrame:
    image = np.full((32, 64, 3), index % 256, dtype=np.uint8)
    return CameraFrame(image, 1_000_000 * (index + 1), index)


def test_routes_are_written_labelled_and_complete(tmp_path: Path) -> None:
    recorder = Recorder(tmp_path, camera_profile="sim")
    recorder.offer(frame(0), 0.0, 0.0)  # not recording yet: ignored
    recorder.start_route(Command.LEFT)
    for i in range(1, 6):
        recorder.offer(frame(i), -0.1 * i, 0.5)
    recorder.start_route(Command.RIGHT)  # ends the first route
    for i in range(6, 9):
        recorder.offer(frame(i), 0.2, 0.4)
    recorder.close()
    dataset = load_dataset(tmp_path)
    assert [(r.label, len(r.frames)) for r in dataset.routes] == [
        (Command.LEFT, 5),
        (Command.RIGHT, 3),
    ]
    assert dataset.routes[0].frames[2].steering == -0.3
    assert dataset.routes[0].camera_profile == "sim" and dataset.routes[0].source == "car"
    assert recorder.frames_dropped == 0


def test_offer_drops_instead_of_blocking_when_the_disk_lags(tmp_path: Path) -> None:
    recorder = Recorder(tmp_path, camera_profile="sim", queue_frames=2)
    recorder.start_route(Command.MIDDLE)
    for i in range(200):
        recorder.offer(frame(i), 0.0, 0.5)
    recorder.close()
    assert recorder.frames_dropped > 0
    assert recorder.frames_written + recorder.frames_dropped == 200
    (route,) = load_dataset(tmp_path).routes
    assert len(route.frames) == recorder.frames_written


CRASHING_RECORDER = textwrap.dedent(
    """
    import os, sys, time
    import numpy as np
    from phone_side.car.cameras import CameraFrame
    from phone_side.car.recorder import Recorder
    from shared import Command

    recorder = Recorder(sys.argv[1], camera_profile="sim")
    recorder.start_route(Command.LEFT)
    start = time.monotonic()
    i = 0
    while time.monotonic() - start < 2.0:  # 50 frames a second for two seconds
        image = np.full((32, 64, 3), i % 256, dtype=np.uint8)
        recorder.offer(CameraFrame(image, time.monotonic_ns(), i), 0.0, 0.5)
        i += 1
        time.sleep(0.02)
    print(i, flush=True)
    os._exit(1)  # a crash: no close, no flush
    """
)


def test_a_crash_loses_at_most_about_the_last_second(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-c", CRASHING_RECORDER, str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=Path(__file__).resolve().parents[2],
    )
    offered = int(result.stdout.strip())
    (route_dir,) = tmp_path.iterdir()
    with open(route_dir / "frames.csv", newline="") as f:
        rows = list(csv.reader(f))[1:]
    per_second = offered / 2.0
    # Rows are flushed at least once a second; allow a little for the queue and scheduling.
    assert len(rows) >= offered - 1.3 * per_second, (len(rows), offered)
    for row in rows:
        assert (route_dir / "images" / f"{int(row[0]):06d}.jpg").is_file()
