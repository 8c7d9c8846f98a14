"""Driving-time face of the policy: camera frame (+ optional instruction) -> steering, throttle.

With an instruction the policy uses that command's row of V and ignores p (the paper's advised
mode). Without one it picks the class from p: argmax by default (the safe choice), or by
sampling from p as the paper does (seeded, so runs repeat).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from phone_side.car.camera_profiles import CameraProfile, get_profile
from phone_side.car.policy.checkpoint import Checkpoint, CheckpointError, load_checkpoint
from phone_side.car.policy.model import PolicyNet, to_input
from shared import Command

DEFAULT_MODEL_PATH = Path(__file__).resolve().parent.parent / "models" / "default.pt"

ChooseRule = Literal["argmax", "sample"]


@dataclass(frozen=True)
class PolicyOutput:
    steering: float  # [-1, 1], positive turns right
    throttle: float  # [0, 1]
    command: Command  # the row of V used: the instruction, or the class chosen from p
    probs: tuple[float, float, float]  # p over (LEFT, MIDDLE, RIGHT)
    values: tuple[tuple[float, float], ...]  # V, 3 rows of (steering, throttle)


class DrivingPolicy:
    """A trained PolicyNet with its camera profile, ready to act on raw camera frames.

    `threads` sets torch's intra-op thread count, which is process-wide.
    """

    def __init__(
        self,
        net: PolicyNet,
        profile: CameraProfile,
        *,
        threads: int = 2,
        choose: ChooseRule = "argmax",
        seed: int | None = None,
        checkpoint: Checkpoint | None = None,
    ) -> None:
        if choose not in ("argmax", "sample"):
            raise ValueError(f"choose must be 'argmax' or 'sample', got {choose!r}")
        torch.set_num_threads(threads)
        self.net = net.train(False)  # inference mode: dropout off
        self.profile = profile
        self.choose = choose
        self.checkpoint = checkpoint
        self._rng = np.random.default_rng(seed)

    @classmethod
    def load(
        cls,
        path: str | Path | None = None,
        threads: int = 2,
        choose: ChooseRule = "argmax",
        seed: int | None = None,
    ) -> DrivingPolicy:
        """Load a checkpoint; None means the shipped default (phone_side/car/models/default.pt)."""
        path = Path(path) if path is not None else DEFAULT_MODEL_PATH
        if path == DEFAULT_MODEL_PATH and not path.is_file():
            raise CheckpointError(
                f"the default policy {path} is missing; train one with `codriver-car train` "
                "(see docs/policy.md) or pass a model path"
            )
        ckpt = load_checkpoint(path)
        return cls(
            ckpt.build(),
            get_profile(ckpt.camera_profile),
            threads=threads,
            choose=choose,
            seed=seed,
            checkpoint=ckpt,
        )

    def preprocess(self, image_rgb: np.ndarray) -> np.ndarray:
        """Camera frame (H, W, 3) uint8 RGB -> the network's (160, 320, 3) uint8 input."""
        return self.profile.apply(image_rgb)

    @torch.inference_mode()
    def act_preprocessed(
        self, input_rgb: np.ndarray, instruction: Command | None = None
    ) -> PolicyOutput:
        """Like act(), for a frame already through `preprocess` (lets callers time the parts)."""
        x = to_input(torch.from_numpy(input_rgb).unsqueeze(0))  # (1, 3, 160, 320)
        V, logits = self.net(x)
        V_np = V[0].numpy()  # (3, 2)
        probs = torch.softmax(logits[0], dim=-1).numpy()  # (3,)
        if instruction is not None:
            command = Command(instruction)
        elif self.choose == "sample":
            command = Command.from_row(int(self._rng.choice(3, p=probs / probs.sum())))
        else:
            command = Command.from_row(int(np.argmax(probs)))
        steering, throttle = V_np[command.row]
        return PolicyOutput(
            steering=float(steering),
            throttle=float(throttle),
            command=command,
            probs=(float(probs[0]), float(probs[1]), float(probs[2])),
            values=tuple((float(s), float(t)) for s, t in V_np),
        )

    def act(self, image_rgb: np.ndarray, instruction: Command | None = None) -> PolicyOutput:
        """Camera frame as the camera gives it (H, W, 3) uint8 RGB -> actions and the class."""
        return self.act_preprocessed(self.preprocess(image_rgb), instruction)
