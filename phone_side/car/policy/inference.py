"""The policy on PyTorch: a checkpoint's PolicyNet with its camera profile, acting on raw
camera frames. torch's thread count is process-wide, so it is set by an explicit call
(`set_torch_threads`), never by building a policy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from phone_side.car.camera_profiles import CameraProfile, get_profile
from phone_side.car.policy.checkpoint import Checkpoint, load_checkpoint
from phone_side.car.policy.model import PolicyNet, to_input
from phone_side.car.policy.output import Chooser, ChooseRule, PolicyOutput, heads
from phone_side.car.settings import Mirror
from shared import Command


def set_torch_threads(threads: int) -> None:
    """torch's intra-op threads for this whole process."""
    torch.set_num_threads(threads)


class DrivingPolicy:
    """A trained PolicyNet with its camera profile, ready to act on raw camera frames. The net
    is the policy's own: building one sets the net's mode (eval, and the mirrored decision)."""

    def __init__(
        self,
        net: PolicyNet,
        profile: CameraProfile,
        *,
        choose: ChooseRule = "argmax",
        seed: int | None = None,
        checkpoint: Checkpoint | None = None,
        mirror: Mirror = "off",
    ) -> None:
        self.net = net.train(False)  # inference mode: dropout off
        self.net.mirror_decision = mirror == "decision"  # a layout's decision (model.py)
        self.profile = profile
        self.chooser = Chooser(choose, seed)
        self.checkpoint = checkpoint
        self.mirror = mirror == "average"  # each frame with its mirror image (output.heads)

    @classmethod
    def load(
        cls,
        path: str | Path,
        choose: ChooseRule = "argmax",
        seed: int | None = None,
        mirror: Mirror = "off",
    ) -> DrivingPolicy:
        ckpt = load_checkpoint(path)
        return cls(
            ckpt.build(), get_profile(ckpt.camera_profile), choose=choose, seed=seed,
            checkpoint=ckpt, mirror=mirror,
        )  # fmt: skip

    def preprocess(self, image_rgb: np.ndarray) -> np.ndarray:
        """Camera frame (H, W, 3) uint8 RGB -> the network's (160, 320, 3) uint8 input."""
        return self.profile.apply(image_rgb)

    @torch.inference_mode()
    def act_preprocessed(
        self, input_rgb: np.ndarray, instruction: Command | None = None
    ) -> PolicyOutput:
        """Like act(), for a frame already through `preprocess` (lets callers time the parts)."""
        V, probs = heads(self._forward, input_rgb, self.mirror)
        return self.chooser.output(V, probs, instruction)

    def _forward(self, batch_rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        V, logits = self.net(to_input(torch.from_numpy(batch_rgb)))  # (B, 3, 160, 320) in
        return V.numpy(), torch.softmax(logits, dim=-1).numpy()

    def act(self, image_rgb: np.ndarray, instruction: Command | None = None) -> PolicyOutput:
        """Camera frame as the camera gives it (H, W, 3) uint8 RGB -> actions and the class."""
        return self.act_preprocessed(self.preprocess(image_rgb), instruction)
