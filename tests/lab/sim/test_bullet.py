"""Importing the simulator prints nothing: pybullet's C banner never reaches a command's
output."""

from __future__ import annotations

import subprocess
import sys


def test_the_simulator_imports_silently() -> None:
    code = "import phone_side.lab.sim.hallway_sim; print('imported')"
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True
    )
    assert done.stdout == "imported\n"
    assert "pybullet" not in done.stderr
