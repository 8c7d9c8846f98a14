"""The paper's loss, written once: L = (V[c,0] - y_s)^2 + (V[c,1] - y_t)^2 - k * log p[c]."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from shared import Command


def policy_loss(
    V: torch.Tensor,
    logits: torch.Tensor,
    label: torch.Tensor,
    steering: torch.Tensor,
    throttle: torch.Tensor,
    k: float,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Batch mean of the paper's per-sample loss, and its parts (for logging).

    V (B, 3, 2), logits (B, 3), label (B,) int64 route class, steering/throttle (B,).
    Only the labelled row of V is trained: the other rows are the other route types' actions.
    An empty batch (every frame a wait frame) gives 0.
    """
    B = V.shape[0]
    if B == 0:
        zero = V.sum() * 0.0
        return zero, dict.fromkeys(("steer_mse", "throttle_mse", "nll"), zero)
    V_c = V[torch.arange(B), label]  # (B, 2): the row of the route's own class
    steer_sq = (V_c[:, 0] - steering) ** 2  # (B,)
    throttle_sq = (V_c[:, 1] - throttle) ** 2  # (B,)
    nll = F.cross_entropy(logits, label, reduction="none")  # (B,) = -log p[c], stably
    loss = (steer_sq + throttle_sq + k * nll).mean()
    parts = {"steer_mse": steer_sq.mean(), "throttle_mse": throttle_sq.mean(), "nll": nll.mean()}
    return loss, parts


def centre_frames(label: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """(B,) bool: the frames the expert's MIDDLE action `target` (B, 2; NaN rows where it is
    not taught: no geometry, or not a wait frame) teaches V's MIDDLE row on, those whose label
    is another."""
    return torch.isfinite(target).all(dim=1) & (label != Command.MIDDLE.row)


def centre_loss(V: torch.Tensor, label: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """V's MIDDLE row against `target` on `centre_frames`, summed over them and divided by the
    batch: each such frame weighs as a MIDDLE sample of the paper's loss would."""
    known = centre_frames(label, target)
    if not bool(known.any()):
        return V.sum() * 0.0
    error = (V[known, Command.MIDDLE.row] - target[known]) ** 2
    return error.sum() / V.shape[0]


# Typical spread of each of dataset.GEOMETRY_FIELDS on the generated train routes (offset m,
# heading rad, distance ahead m, group across m): each field weighs about as much as the others.
GEOMETRY_SCALE = (0.4, 0.26, 1.5, 0.32)


def geometry_loss(predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean squared error of the auxiliary geometry head in GEOMETRY_SCALE units, over the rows
    whose target is known (routes from a real car have none: NaN rows), 0 when none is."""
    known = torch.isfinite(target).all(dim=1)
    if not bool(known.any()):
        return predicted.sum() * 0.0
    scale = torch.tensor(GEOMETRY_SCALE, dtype=predicted.dtype)
    return (((predicted[known] - target[known]) / scale) ** 2).mean()


def layout_loss(
    logits: torch.Tensor, layout: torch.Tensor, grid_hw: tuple[int, int]
) -> torch.Tensor:
    """Cross-entropy of a layout head's per-patch logits (B, gh * gw, C) against
    the share of each class in that patch of `layout` (B, *LAYOUT_HW) int64, over the frames
    whose layout is known (rows of -1 where a route has none), 0 when none is."""
    known = layout[:, 0, 0] >= 0
    if not bool(known.any()):
        return logits.sum() * 0.0
    share = layout_shares(layout[known], logits.shape[-1], grid_hw)
    return -(share * F.log_softmax(logits[known], dim=-1)).sum(-1).mean()


def layout_shares(layout: torch.Tensor, classes: int, grid_hw: tuple[int, int]) -> torch.Tensor:
    """(B, gh * gw, classes): each class's share of the layout cells under each patch of the
    backbone's grid, the patches in its token order (row by row)."""
    one_hot = F.one_hot(layout, classes).permute(0, 3, 1, 2).float()  # (B, C, H, W)
    return F.adaptive_avg_pool2d(one_hot, grid_hw).flatten(2).transpose(1, 2)
