"""The gymnasium face and the command line (snapshot)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from gymnasium.utils.env_checker import check_env
from PIL import Image

from phone_side.cli import main
from phone_side.lab.sim.gym_env import HallwayEnv


def test_gym_env_passes_the_checker() -> None:
    env = HallwayEnv("S010", width=32, height=16)
    try:
        check_env(env, skip_render_check=True)
        obs, info = env.reset(seed=0)
        assert obs.shape == (16, 32, 3) and info["oracle"] == "RIGHT"
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(np.array([0.0, 1.0], np.float32))
            total += reward
            done = terminated or truncated
        assert terminated and info["outcome"].kind == "collision" and total < 0
    finally:
        env.close()


def test_snapshot_cli_writes_a_png(tmp_path: Path) -> None:
    out = tmp_path / "zigzag.png"
    assert main(["sim", "snapshot", "--scenario", "zigzag", "--out", str(out)]) == 0
    with Image.open(out) as image:
        assert image.width > 600 and image.height > 400


def test_bad_scenario_is_a_clean_error(tmp_path: Path) -> None:
    assert main(["sim", "snapshot", "--scenario", "nope", "--out", str(tmp_path / "x.png")]) == 2
