"""Ordinary mistakes in the lab's commands and on the car's: one line naming what is wrong,
exit 2, no traceback."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from phone_side.cli import main
from tests.conftest import free_tcp_port


@pytest.mark.parametrize(
    ("argv", "names"),
    [
        (["sim", "snapshot", "--scenario", "no-such-scene", "--out", "x.png"], "no-such-scene"),
        (
            ["collect", "--scenario", "no-such-scene", "--routes", "1", "--out", "c"],
            "no-such-scene",
        ),
        (["train", "--data", "no-such-data", "--out", "p.pt"], "no-such-data"),
        (["drive", "--scenario", "no-such-scene", "--advisor", "none"], "no-such-scene"),
        (["drive", "--advisor", "none", "--policy", "no-such.pt"], "no-such.pt"),
        (["drive", "--advisor", "none", "--rate", "0"], "--rate"),
    ],
)
def test_one_line_and_exit_2(
    argv: list[str], names: str, tmp_path: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    captured = capsys.readouterr()
    (line,) = captured.out.strip().splitlines()
    assert line.startswith(f"codriver-car {argv[0]}: error: ") and names in line
    assert "Traceback" not in captured.err


def test_a_camera_that_does_not_fit_the_policy_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A phone-sized video (640x480) and the shipped policy, trained on the simulator's
    320x160 renders: the drive stops at the first frame and says which sizes disagree."""
    video = tmp_path / "phone.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), 30, (640, 480))
    for value in range(30):
        writer.write(np.full((480, 640, 3), value * 8, np.uint8))
    writer.release()
    argv = ["drive", "--platform", "dry-run", "--camera", str(video), "--advisor", "none"]
    assert main(argv) == 2
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-1].startswith("codriver-car drive: error: the camera gives 640x480 (WxH)")
    assert "'sim' takes 320x160" in lines[-1]


def test_an_endpoint_where_nothing_listens_is_named(capsys: pytest.CaptureFixture[str]) -> None:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    assert main(["drive", "--advisor", "none", "--mode", "client", "--connect", endpoint]) == 2
    (line,) = capsys.readouterr().out.strip().splitlines()
    assert line.startswith("codriver-car drive: error: cannot open zenoh session")
    assert endpoint in line and ".rs:" not in line
