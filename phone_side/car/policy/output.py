"""From the network's two heads to an action, the same for every runtime (torch, ONNX).

With an instruction the policy uses that command's row of V and ignores p (the paper's advised
mode). Without one it picks the class from p: argmax by default (the safe choice), or by
sampling from p as the paper does (seeded, so runs repeat).

Mirrored (`--mirror average`), each frame is judged twice, as it is and as its mirror image,
and the two answers are averaged with the mirror's LEFT and RIGHT swapped and its steering
negated. The task is the same either way round, but a network trained on flipped frames is
only nearly symmetric; the average is exactly so. (`--mirror decision` mirrors inside the
network instead, at a fraction of the cost: model.PolicyNet.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from shared import Command

ChooseRule = Literal["argmax", "sample"]


@dataclass(frozen=True)
class PolicyOutput:
    steering: float  # [-1, 1], positive turns right
    throttle: float  # [0, 1]
    command: Command  # the row of V used: the instruction, or the class chosen from p
    probs: tuple[float, float, float]  # p over (LEFT, MIDDLE, RIGHT)
    values: tuple[tuple[float, float], ...]  # V, 3 rows of (steering, throttle)


class Chooser:
    """Picks the row of V for one frame; `rule` and `seed` fixed at construction."""

    def __init__(self, rule: ChooseRule = "argmax", seed: int | None = None) -> None:
        if rule not in ("argmax", "sample"):
            raise ValueError(f"choose must be 'argmax' or 'sample', got {rule!r}")
        self.rule = rule
        self._rng = np.random.default_rng(seed)

    def output(
        self, values: np.ndarray, probs: np.ndarray, instruction: Command | None
    ) -> PolicyOutput:
        """values: V (3, 2); probs: p (3,); the instruction's row, else one chosen from p."""
        if instruction is not None:
            command = Command(instruction)
        elif self.rule == "sample":
            command = Command.from_row(int(self._rng.choice(3, p=probs / probs.sum())))
        else:
            command = Command.from_row(int(np.argmax(probs)))
        steering, throttle = values[command.row]
        return PolicyOutput(
            steering=float(steering),
            throttle=float(throttle),
            command=command,
            probs=(float(probs[0]), float(probs[1]), float(probs[2])),
            values=tuple((float(s), float(t)) for s, t in values),
        )


# The network on a batch of frames: (B, H, W, 3) uint8 -> V (B, 3, 2) and p (B, 3)
Forward = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
MIRRORED_ROWS = [2, 1, 0]  # a mirror image's LEFT is the frame's RIGHT
_MIRRORED_ACTION = np.array([-1.0, 1.0], np.float32)  # its steering is negated


def heads(forward: Forward, input_rgb: np.ndarray, mirror: bool) -> tuple[np.ndarray, np.ndarray]:
    """V (3, 2) and p (3,) for one frame through the network's input size; mirrored, the
    average of the frame's and its mirror image's, both in one batch."""
    if not mirror:
        V, p = forward(input_rgb[np.newaxis])
        return V[0], p[0]
    V, p = forward(np.stack([input_rgb, input_rgb[:, ::-1]]))
    return (
        (V[0] + V[1][MIRRORED_ROWS] * _MIRRORED_ACTION) / 2,
        (p[0] + p[1][MIRRORED_ROWS]) / 2,
    )
