"""From the network's two heads to an action, the same for every runtime (torch, ONNX).

With an instruction the policy uses that command's row of V and ignores p (the paper's advised
mode). Without one it picks the class from p: argmax by default (the safe choice), or by
sampling from p as the paper does (seeded, so runs repeat).
"""

from __future__ import annotations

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
