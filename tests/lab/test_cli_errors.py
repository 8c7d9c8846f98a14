"""Ordinary mistakes in the lab's commands and on the car's: one line naming what is wrong,
exit 2, no traceback."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from phone_side.car.policy.files import DEFAULT_MODEL_PATH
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
        (["eval", "--scenario", "zigzag", "--advisors", "oracle"], "--advisors"),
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


def _video(path: Path, width: int, height: int) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 30, (width, height))
    for value in range(30):
        writer.write(np.full((height, width, 3), value * 8, np.uint8))
    writer.release()
    return path


def test_a_camera_that_does_not_fit_the_policy_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A phone-sized video (640x480) and the shipped `sim.pt`, trained on the simulator's
    320x160 renders: the drive stops at the first frame and says which sizes disagree."""
    video = _video(tmp_path / "phone.avi", 640, 480)
    sim_policy = DEFAULT_MODEL_PATH.with_name("sim.pt")
    argv = ["drive", "--platform", "dry-run", "--camera", str(video), "--advisor", "none",
            "--policy", str(sim_policy)]  # fmt: skip
    assert main(argv) == 2
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-1].startswith("codriver-car drive: error: the camera gives 640x480 (WxH)")
    assert "'sim' takes 320x160" in lines[-1]


def test_the_default_policy_drives_from_a_phone_sized_camera(tmp_path: Path) -> None:
    """The README's car command with no --policy: the default takes a 640x480 camera through
    its crop and drives on its own head (no advisor) until Ctrl-C."""
    video = _video(tmp_path / "phone.avi", 640, 480)
    drive = subprocess.Popen(
        [sys.executable, "-m", "phone_side.cli", "drive", "--platform", "dry-run",
         "--camera", str(video), "--advisor", "none"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    assert drive.stdout is not None
    seen: list[str] = []
    deadline = time.monotonic() + 60
    try:  # the dry-run actuator logs every second, so a line comes at least that often
        for line in drive.stdout:
            seen.append(line)
            if "-> fallback" in line or "error" in line or time.monotonic() > deadline:
                break
        drive.send_signal(signal.SIGINT)
        rest, _ = drive.communicate(timeout=30)
    finally:
        if drive.poll() is None:
            drive.kill()
    log = "".join(seen) + rest
    assert "-> fallback" in log and "error" not in log, log
    assert "dry-run: stopped after" in log


def test_an_endpoint_where_nothing_listens_is_named(capsys: pytest.CaptureFixture[str]) -> None:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    assert main(["drive", "--advisor", "none", "--mode", "client", "--connect", endpoint]) == 2
    (line,) = capsys.readouterr().out.strip().splitlines()
    assert line.startswith("codriver-car drive: error: cannot open zenoh session")
    assert endpoint in line and ".rs:" not in line
