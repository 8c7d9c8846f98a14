"""Load pretrained ViT weights from a local file: torchvision or timm state dicts.

Our backbone uses timm's names, so a timm `vit_base_patch16_224` state dict maps one-to-one and
a torchvision `vit_b_16` one by a fixed renaming. The ImageNet classifier (`heads.*` / `head.*`)
is dropped: the policy has its own heads. The position embedding of a square checkpoint
(224/16 -> 14x14) is resized to the policy's grid (320x160 -> 10x20).
"""

from __future__ import annotations

import re
from pathlib import Path

import torch

from phone_side.car.policy.vit import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    ViT,
    resize_pos_embed,
    square_grid,
)
from shared import CodriverError


class PretrainedWeightsError(CodriverError):
    """The weight file does not fit the backbone: names the missing/unexpected keys or shapes."""


# Pixel statistics the reference weights were trained with (timm's ViT-B/16 augreg: 0.5/0.5).
PIXEL_STATS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "torchvision": (IMAGENET_MEAN, IMAGENET_STD),
    "timm": ((0.5, 0.5, 0.5), (0.5, 0.5, 0.5)),
}

_TORCHVISION_RULES = [
    (r"^conv_proj\.(weight|bias)$", r"patch_embed.proj.\1"),
    (r"^class_token$", "cls_token"),
    (r"^encoder\.pos_embedding$", "pos_embed"),
    (r"^encoder\.ln\.(weight|bias)$", r"norm.\1"),
    (r"^encoder\.layers\.encoder_layer_(\d+)\.ln_1\.(weight|bias)$", r"blocks.\1.norm1.\2"),
    (r"^encoder\.layers\.encoder_layer_(\d+)\.ln_2\.(weight|bias)$", r"blocks.\1.norm2.\2"),
    (
        r"^encoder\.layers\.encoder_layer_(\d+)\.self_attention\.in_proj_(weight|bias)$",
        r"blocks.\1.attn.qkv.\2",
    ),
    (
        r"^encoder\.layers\.encoder_layer_(\d+)\.self_attention\.out_proj\.(weight|bias)$",
        r"blocks.\1.attn.proj.\2",
    ),
    # torchvision >= 0.13 names the MLP layers 0 and 3 (an nn.Sequential); older: linear_1/2.
    (
        r"^encoder\.layers\.encoder_layer_(\d+)\.mlp\.(?:0|linear_1)\.(weight|bias)$",
        r"blocks.\1.mlp.fc1.\2",
    ),
    (
        r"^encoder\.layers\.encoder_layer_(\d+)\.mlp\.(?:3|linear_2)\.(weight|bias)$",
        r"blocks.\1.mlp.fc2.\2",
    ),
]
_DROPPED = {"torchvision": re.compile(r"^heads\."), "timm": re.compile(r"^head\.")}


def detect_format(state_dict: dict[str, torch.Tensor]) -> str:
    if "conv_proj.weight" in state_dict:
        return "torchvision"
    if "patch_embed.proj.weight" in state_dict:
        return "timm"
    raise PretrainedWeightsError(
        "neither a torchvision (conv_proj.weight) nor a timm (patch_embed.proj.weight) ViT "
        f"state dict; first keys: {list(state_dict)[:5]}"
    )


def to_backbone_names(
    state_dict: dict[str, torch.Tensor], fmt: str
) -> tuple[dict[str, torch.Tensor], list[str]]:
    """Rename to our backbone's keys; returns (renamed, keys no rule knows)."""
    out: dict[str, torch.Tensor] = {}
    unknown: list[str] = []
    for key, value in state_dict.items():
        if _DROPPED[fmt].match(key):
            continue
        if fmt == "timm":
            out[key] = value
            continue
        for pattern, repl in _TORCHVISION_RULES:
            new_key, n = re.subn(pattern, repl, key)
            if n:
                out[new_key] = value
                break
        else:
            unknown.append(key)
    return out, unknown


def read_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """A state dict from a file; unwraps the common {'model': ...} / {'state_dict': ...}."""
    path = Path(path)
    if not path.is_file():
        raise PretrainedWeightsError(f"weight file not found: {path}")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # any load failure means the file is not a usable state dict
        raise PretrainedWeightsError(f"cannot read weight file {path}: {e}") from None
    for wrapper in ("model", "state_dict"):
        if isinstance(data, dict) and isinstance(data.get(wrapper), dict):
            data = data[wrapper]
    if not isinstance(data, dict):
        raise PretrainedWeightsError(f"{path} does not hold a state dict")
    return data


def load_pretrained(backbone: ViT, state_dict: dict[str, torch.Tensor]) -> str:
    """Copy a torchvision/timm ViT state dict into `backbone` in place; returns the format.

    Raises PretrainedWeightsError naming missing keys, unexpected keys and shape mismatches.
    """
    fmt = detect_format(state_dict)
    renamed, unknown = to_backbone_names(state_dict, fmt)
    if "pos_embed" in renamed:
        pos = renamed["pos_embed"]  # (1, 1 + gh*gw, D)
        try:
            old_grid_hw = square_grid(pos.shape[1] - 1)
        except ValueError as e:
            raise PretrainedWeightsError(f"pos_embed {tuple(pos.shape)}: {e}") from None
        renamed["pos_embed"] = resize_pos_embed(pos, old_grid_hw, backbone.grid_hw)
    own = backbone.state_dict()
    missing = sorted(set(own) - set(renamed))
    unexpected = sorted(unknown + [k for k in renamed if k not in own])
    mismatched = [
        f"{k}: file {tuple(v.shape)} vs model {tuple(own[k].shape)}"
        for k, v in renamed.items()
        if k in own and v.shape != own[k].shape
    ]
    if missing or unexpected or mismatched:
        raise PretrainedWeightsError(
            f"{fmt} weights do not fit the backbone (dim {backbone.cfg.dim}, depth "
            f"{backbone.cfg.depth}, patch {backbone.cfg.patch}): missing keys {missing}; "
            f"unexpected keys {unexpected}; shape mismatches {mismatched}"
        )
    backbone.load_state_dict(renamed)
    return fmt
