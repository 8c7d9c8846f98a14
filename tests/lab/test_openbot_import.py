from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from phone_side.car.dataset import DatasetError, load_dataset
from phone_side.lab.openbot_import import import_openbot, wheels_to_action
from shared import Command

MS = 1_000_000


def write_session(
    root: Path,
    frames_ms: list[int],
    controls: list[tuple[int, int, int]],
    indicator: list[tuple[int, int]],
) -> Path:
    """An OpenBot session as the phone app writes it (headers included, comma separated)."""
    (root / "sensor_data").mkdir(parents=True)
    (root / "images").mkdir()
    rows = [f"{t * MS},{i}" for i, t in enumerate(frames_ms)]
    (root / "sensor_data" / "rgbFrames.txt").write_text("timestamp[ns],frame\n" + "\n".join(rows))
    (root / "sensor_data" / "ctrlLog.txt").write_text(
        "timestamp[ns],leftCtrl,rightCtrl\n"
        + "".join(f"{t * MS},{left},{right}\n" for t, left, right in controls)
    )
    (root / "sensor_data" / "indicatorLog.txt").write_text(
        "timestamp[ns],signal\n" + "".join(f"{t * MS},{s}\n" for t, s in indicator)
    )
    for i in range(len(frames_ms)):
        cv2.imwrite(str(root / "images" / f"{i}_crop.jpeg"), np.full((96, 256, 3), i, np.uint8))
    return root


def test_wheel_mapping() -> None:
    assert wheels_to_action(255, 255, 255) == (0.0, 1.0)  # straight, full throttle
    assert wheels_to_action(255, 0, 255) == (0.5, 0.5)  # left wheel faster: turns right
    assert wheels_to_action(0, 255, 255) == (-0.5, 0.5)


def test_controls_after_first_frame_and_indicator_segments(tmp_path: Path) -> None:
    session = write_session(
        tmp_path / "session_a",
        frames_ms=[0, 10, 20, 30, 40, 50, 60],
        controls=[(15, 200, 100), (35, 0, 0), (45, 100, 200)],  # starts after 2 frames
        indicator=[(25, -1), (55, 1)],
    )
    report = import_openbot(session, tmp_path / "out")
    assert report.frames_in_log == 7
    assert report.dropped_before_first_control == 2  # frames at 0 and 10 ms
    assert report.dropped_stationary == 1  # 40 ms: last control (35) is 0, 0
    ds = load_dataset(tmp_path / "out")
    labels = [(r.label, len(r.frames)) for r in ds.routes]
    # 20 ms: MIDDLE (before the first indicator); 30: LEFT; 50: LEFT; 60: RIGHT
    assert labels == [(Command.MIDDLE, 1), (Command.LEFT, 2), (Command.RIGHT, 1)]
    first = ds.routes[0].frames[0]
    assert first.t_ns == 20 * MS
    assert first.steering == pytest.approx((200 - 100) / 255 / 2, abs=1e-6)
    assert first.throttle == pytest.approx((200 + 100) / 255 / 2, abs=1e-6)
    assert ds.routes[0].camera_profile == "resize" and ds.routes[0].source == "openbot"
    assert ds.routes[2].frames[0].steering < 0  # right wheel faster: turning left


def test_empty_indicator_log_defaults_to_middle(tmp_path: Path) -> None:
    session = write_session(tmp_path / "s", [0, 10, 20], [(0, 150, 150)], [])
    report = import_openbot(session, tmp_path / "out")
    assert report.empty_indicator_log and report.frames_written == 3
    (route,) = load_dataset(tmp_path / "out").routes
    assert route.label is Command.MIDDLE


def test_forced_label(tmp_path: Path) -> None:
    session = write_session(tmp_path / "s", [0, 10], [(0, 150, 150)], [(5, 1)])
    import_openbot(session, tmp_path / "out", label=Command.LEFT)
    assert [r.label for r in load_dataset(tmp_path / "out").routes] == [Command.LEFT]


def test_reverse_is_clipped_and_counted(tmp_path: Path) -> None:
    session = write_session(tmp_path / "s", [0, 10], [(0, -100, -100)], [])
    report = import_openbot(session, tmp_path / "out")
    assert report.clipped_reverse == 2
    assert {f.throttle for f in load_dataset(tmp_path / "out").routes[0].frames} == {0.0}


def test_missing_image_names_the_file(tmp_path: Path) -> None:
    session = write_session(tmp_path / "s", [0, 10], [(0, 150, 150)], [])
    (session / "images" / "1_crop.jpeg").unlink()
    with pytest.raises(DatasetError, match=r"1_crop\.jpeg"):
        import_openbot(session, tmp_path / "out")


def test_missing_or_bad_logs_name_the_file(tmp_path: Path) -> None:
    session = write_session(tmp_path / "s", [0], [(0, 1, 1)], [])
    (session / "sensor_data" / "ctrlLog.txt").unlink()
    with pytest.raises(DatasetError, match=r"ctrlLog\.txt"):
        import_openbot(session, tmp_path / "out")
    (session / "sensor_data" / "ctrlLog.txt").write_text("timestamp[ns],leftCtrl,rightCtrl\n")
    with pytest.raises(DatasetError, match="no control events"):
        import_openbot(session, tmp_path / "out")
    (session / "sensor_data" / "ctrlLog.txt").write_text("h\n0,1,1\n")
    (session / "sensor_data" / "indicatorLog.txt").write_text("h\n0,x\n")
    with pytest.raises(DatasetError, match=r"indicatorLog\.txt line 2"):
        import_openbot(session, tmp_path / "out")
    (session / "sensor_data" / "indicatorLog.txt").write_text("h\n0,2\n")
    with pytest.raises(DatasetError, match="signal 2"):
        import_openbot(session, tmp_path / "out")
