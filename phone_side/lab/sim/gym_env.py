"""HallwaySim as a gymnasium.Env, for the robot-learning ecosystem (RL, other imitation tools).

observation: the camera image, (H, W, 3) uint8 RGB. action: [steering, throttle] in
[-1, 1] x [0, 1]. reward: metres of progress down the hallway per step, +10 at the goal, -10 on
a collision or going off course. terminated: success, collision, off course; truncated:
timeout. info: pose, oracle instruction and, at the end, the outcome.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from phone_side.lab.sim.hallway_sim import HallwaySim
from phone_side.lab.sim.scenario import Scenario

END_REWARD = 10.0


class HallwayEnv(gym.Env[np.ndarray, np.ndarray]):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}  # noqa: RUF012 (gymnasium API)

    def __init__(
        self,
        scenario: Scenario | str | Path = "S010",
        width: int = 320,
        height: int = 160,
        control_hz: float = 30.0,
        lighting: str | None = None,
        render_mode: str | None = "rgb_array",
    ) -> None:
        self.sim = HallwaySim(
            scenario, width=width, height=height, control_hz=control_hz, lighting=lighting
        )
        self.render_mode = render_mode
        self.observation_space = gym.spaces.Box(0, 255, (height, width, 3), np.uint8)
        self.action_space = gym.spaces.Box(
            np.array([-1.0, 0.0], np.float32), np.array([1.0, 1.0], np.float32), dtype=np.float32
        )
        self._image: np.ndarray | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._image = self.sim.reset(seed)
        return self._image, self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        x0_m = self.sim.pose[0]
        steering, throttle = (float(a) for a in np.asarray(action, np.float64).reshape(2))
        result = self.sim.step(steering, throttle)
        self._image = result.image
        reward = self.sim.pose[0] - x0_m
        info = self._info()
        outcome = result.outcome
        terminated = outcome is not None and outcome.kind != "timeout"
        truncated = outcome is not None and outcome.kind == "timeout"
        if outcome is not None:
            info["outcome"] = outcome
            if outcome.kind == "success":
                reward += END_REWARD
            elif outcome.kind in ("collision", "off_course"):
                reward -= END_REWARD
        return result.image, reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        return self._image

    def close(self) -> None:
        self.sim.close()

    def _info(self) -> dict[str, Any]:
        return self.sim.frame_meta()
