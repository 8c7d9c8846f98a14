"""SIGTERM to `codriver-car` unwinds like Ctrl-C: the advisor process it started is stopped."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from tests.conftest import wait_until


def test_sigterm_stops_the_demo_and_its_advisor(random_policy: Path, tmp_path: Path) -> None:
    demo = subprocess.Popen(
        [sys.executable, "-m", "phone_side.cli", "demo", "--policy", str(random_policy),
         "--out", str(tmp_path), "--max-seconds", "60"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    assert demo.stdout is not None
    server_pid = None
    deadline = time.monotonic() + 60
    for line in demo.stdout:
        if line.startswith("advisor: codriver-server pid"):
            server_pid = int(line.split()[3].rstrip(","))
        if line.startswith("driving") or time.monotonic() > deadline:
            break
    assert server_pid is not None
    demo.send_signal(signal.SIGTERM)
    assert demo.wait(timeout=30) != 0
    assert wait_until(lambda: not _alive(server_pid), timeout_s=15)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as stat:  # a zombie has exited; only its parent's wait remains
        return stat.read().split()[2] != "Z"
