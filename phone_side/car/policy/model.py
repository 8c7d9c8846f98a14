"""The policy network: a ViT backbone and the paper's two heads (after Behavior Transformers).

- V: per-class action values, (3, 2): rows LEFT, MIDDLE, RIGHT (`Command.row`), columns
  steering (tanh, in [-1, 1]) and throttle (sigmoid, in [0, 1]).
- class logits, (3,): p = softmax(logits) is the policy's own guess of the route type.
"""

from __future__ import annotations

import torch
from torch import nn

from phone_side.car.policy.vit import ViT, ViTConfig

NUM_CLASSES = 3  # LEFT, MIDDLE, RIGHT
NUM_ACTIONS = 2  # steering, throttle


class PolicyNet(nn.Module):
    def __init__(self, cfg: ViTConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.backbone = ViT(cfg)
        self.action_head = nn.Linear(cfg.dim, NUM_CLASSES * NUM_ACTIONS)
        self.class_head = nn.Linear(cfg.dim, NUM_CLASSES)
        for head in (self.action_head, self.class_head):
            nn.init.zeros_(head.weight)  # start at V = (0, 0.5), p uniform: a calm first drive
            nn.init.zeros_(head.bias)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x: (B, 3, H, W) float in [0, 1] -> V (B, 3, 2) bounded, class logits (B, 3)."""
        return self.heads(self.backbone(x))

    def heads(self, feat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The class-token feature (B, D) -> V and class logits (training reads the feature for
        its auxiliary head)."""
        raw = self.action_head(feat).view(-1, NUM_CLASSES, NUM_ACTIONS)  # (B, 3, 2)
        V = torch.stack([torch.tanh(raw[..., 0]), torch.sigmoid(raw[..., 1])], dim=-1)
        return V, self.class_head(feat)


class ExportedPolicy(nn.Module):
    """What export writes: uint8 HWC frames already through the camera profile -> V and p.

    Taking uint8 (B, H, W, 3) RGB keeps the phone side trivial: no float conversion, no layout
    change, no softmax to re-implement.
    """

    def __init__(self, net: PolicyNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, image_u8: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        V, logits = self.net(to_input(image_u8))
        return V, torch.softmax(logits, dim=-1)


def to_input(images_u8: torch.Tensor) -> torch.Tensor:
    """(B, H, W, 3) uint8 RGB -> (B, 3, H, W) float in [0, 1], the network's input."""
    return images_u8.permute(0, 3, 1, 2).float().div_(255.0)
