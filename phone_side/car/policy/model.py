"""The policy network: a ViT backbone and the paper's two heads (after Behavior Transformers).

- V: per-class action values, (3, 2): rows LEFT, MIDDLE, RIGHT (`Command.row`), columns
  steering (tanh, in [-1, 1]) and throttle (sigmoid, in [0, 1]).
- class logits, (3,): p = softmax(logits) is the policy's own guess of the route type.

The heads read what `ViTConfig.decide_from` names. "token": the class token, as in the paper.
"layout": what the network sees in each patch, each LAYOUT_CLASSES share (floor, wall,
obstacle), through a small MLP. The layout is learnt from the simulator's ground truth
(training's layout loss) and passed to the heads detached, so the decision is a function of
where things are and nothing of how they look: new colours, kinds and light change the
layout head's inputs, never the decision's. Trained that way, the heads drive every course of
the recipe's check from the simulator's true layout (docs/policy.md).

`mirror_decision` (the car's `--mirror decision`) decides on the layout and on the layout
flipped left for right, and averages the two with the flipped one's LEFT and RIGHT swapped and
its steering negated. The decision is then exactly symmetric, for the cost of the small MLP
twice: trained on flipped frames, the heads alone were only nearly so, and leaned left. A
policy deciding from the class token has no layout to mirror and decides as before.
"""

from __future__ import annotations

import torch
from torch import nn

from phone_side.car.dataset import LAYOUT_CLASSES
from phone_side.car.policy.output import MIRRORED_ROWS
from phone_side.car.policy.vit import ViT, ViTConfig

NUM_CLASSES = 3  # LEFT, MIDDLE, RIGHT
NUM_ACTIONS = 2  # steering, throttle
LAYOUT_HIDDEN = 256  # width of the MLP between the layout and the heads


class PolicyNet(nn.Module):
    def __init__(self, cfg: ViTConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.backbone = ViT(cfg)
        width = cfg.dim
        self.layout_head: nn.Linear | None = None
        self.trunk: nn.Module = nn.Identity()
        if cfg.decide_from == "layout":
            gh, gw = cfg.grid_hw
            self.layout_head = nn.Linear(cfg.dim, len(LAYOUT_CLASSES))
            self.trunk = nn.Sequential(
                nn.Linear(gh * gw * len(LAYOUT_CLASSES), LAYOUT_HIDDEN),
                nn.GELU(),
                nn.Linear(LAYOUT_HIDDEN, LAYOUT_HIDDEN),
                nn.GELU(),
            )
            width = LAYOUT_HIDDEN
        self.action_head = nn.Linear(width, NUM_CLASSES * NUM_ACTIONS)
        self.class_head = nn.Linear(width, NUM_CLASSES)
        for head in (self.action_head, self.class_head):
            nn.init.zeros_(head.weight)  # start at V = (0, 0.5), p uniform: a calm first drive
            nn.init.zeros_(head.bias)
        self.mirror_decision = False  # set by the car (--mirror decision), never by training

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x: (B, 3, H, W) float in [0, 1] -> V (B, 3, 2) bounded, class logits (B, 3)."""
        V, logits, _ = self.decide(self.backbone.tokens(x))
        return V, logits

    def decide(
        self, tokens: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """The backbone's tokens (B, 1 + N, D) -> V, class logits and, deciding from the layout,
        its per-patch logits (B, N, LAYOUT_CLASSES) (training scores them; None otherwise)."""
        layout_logits = None
        if self.layout_head is None:
            feat = tokens[:, 0]
        else:
            if tokens.shape[1] - 1 != self.cfg.grid_hw[0] * self.cfg.grid_hw[1]:
                raise ValueError(
                    f"a policy deciding from the layout takes {self.cfg.image_hw} (HxW) inputs"
                )
            layout_logits = self.layout_head(tokens[:, 1:])
            layout = torch.softmax(layout_logits, dim=-1).detach()
            if self.mirror_decision:
                V, logits = self._mirrored_decision(layout)
                return V, logits, layout_logits
            feat = self.trunk(layout.flatten(1))
        V, logits = self._heads(feat)
        return V, logits, layout_logits

    def _heads(self, feat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        raw = self.action_head(feat).view(-1, NUM_CLASSES, NUM_ACTIONS)  # (B, 3, 2)
        V = torch.stack([torch.tanh(raw[..., 0]), torch.sigmoid(raw[..., 1])], dim=-1)
        return V, self.class_head(feat)

    def _mirrored_decision(self, layout: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The decision on layout (B, N, C) averaged with that on its mirror, in one batch."""
        B, N, C = layout.shape
        gh, gw = self.cfg.grid_hw
        flipped = layout.view(B, gh, gw, C)[:, :, torch.arange(gw - 1, -1, -1)].reshape(B, N, C)
        V, logits = self._heads(self.trunk(torch.cat([layout, flipped]).flatten(1)))
        steering, throttle = V[B:, MIRRORED_ROWS].unbind(-1)  # the mirror's LEFT is RIGHT
        V = (V[:B] + torch.stack([-steering, throttle], dim=-1)) / 2
        return V, (logits[:B] + logits[B:, MIRRORED_ROWS]) / 2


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
