"""A Vision Transformer backbone in plain PyTorch, from a CPU-sized one up to ViT-B/16.

Module and parameter names follow timm's `VisionTransformer` (patch_embed.proj, cls_token,
pos_embed, blocks.N.{norm1,attn.qkv,attn.proj,norm2,mlp.fc1,mlp.fc2}, norm), so timm weights
load one-to-one and torchvision weights by a fixed renaming (see pretrained.py).

Inputs need not be square: a 320x160 image with 16-pixel patches is a 10x20 grid of tokens.
The position embedding is stored for the configured grid and bicubically resized when a
checkpoint (or an input) has another grid. `downsample` averages the input over n x n pixels
before the patches: a quarter of the tokens, so about four times the training samples a second
for a CPU-trained policy, and the exported model still takes the full frame.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
INPUT_NORMS = ("fixed", "per_image")
DECIDE_FROM = ("token", "layout")


@dataclass(frozen=True)
class ViTConfig:
    """Backbone shape (and which of its outputs the policy decides from). image_hw is the
    network's input; the position embedding is laid out for the grid of image_hw / downsample
    in patches."""

    dim: int = 128
    depth: int = 4
    heads: int = 4
    mlp_ratio: float = 4.0
    patch: int = 16
    image_hw: tuple[int, int] = (160, 320)
    pixel_mean: tuple[float, float, float] = IMAGENET_MEAN
    pixel_std: tuple[float, float, float] = IMAGENET_STD
    dropout: float = 0.0
    # "fixed": normalise by pixel_mean / pixel_std; "per_image": by each image's own channel
    # means and deviations (grey-world white balance and exposure: dim or tinted light looks
    # like normal light to the network)
    input_norm: str = "fixed"
    downsample: int = 1  # average n x n input pixels before the patches
    # what the policy's heads read (model.PolicyNet): "token", the class token (the paper's);
    # "layout", the layout the network sees in every patch (floor / wall / obstacle)
    decide_from: str = "token"

    def __post_init__(self) -> None:
        if self.input_norm not in INPUT_NORMS:
            raise ValueError(f"input_norm must be one of {INPUT_NORMS}, got {self.input_norm!r}")
        if self.decide_from not in DECIDE_FROM:
            raise ValueError(f"decide_from must be one of {DECIDE_FROM}, got {self.decide_from!r}")
        if self.dim % self.heads:
            raise ValueError(f"dim {self.dim} must be divisible by heads {self.heads}")
        if self.downsample < 1:
            raise ValueError(f"downsample must be >= 1, got {self.downsample}")
        h, w = self.image_hw
        if h % self.stride or w % self.stride:
            raise ValueError(
                f"image_hw {self.image_hw} must be divisible by patch x downsample {self.stride}"
            )

    @property
    def stride(self) -> int:
        """Input pixels per patch side."""
        return self.patch * self.downsample

    @property
    def grid_hw(self) -> tuple[int, int]:
        return self.image_hw[0] // self.stride, self.image_hw[1] // self.stride

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ViTConfig:
        known = {f for f in cls.__dataclass_fields__}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown ViTConfig fields: {sorted(unknown)}")
        d = dict(d)
        for key in ("image_hw", "pixel_mean", "pixel_std"):
            if key in d:
                d[key] = tuple(d[key])
        return cls(**d)


# Named sizes. `micro` is the car's default (p50 forward <= 10 ms at 320x160 on 2 CPU threads);
# `tiny`, `small`, `base` are the standard ViT-Ti/16, ViT-S/16 and ViT-B/16 (the paper's).
SIZES: dict[str, ViTConfig] = {
    "micro": ViTConfig(dim=128, depth=4, heads=4),
    "micro-half": ViTConfig(dim=128, depth=4, heads=4, downsample=2),  # micro at half resolution
    "mini": ViTConfig(dim=192, depth=6, heads=3),
    "tiny": ViTConfig(dim=192, depth=12, heads=3),
    "small": ViTConfig(dim=384, depth=12, heads=6),
    "base": ViTConfig(dim=768, depth=12, heads=12),
}


class PatchEmbed(nn.Module):
    def __init__(self, cfg: ViTConfig) -> None:
        super().__init__()
        self.proj = nn.Conv2d(3, cfg.dim, kernel_size=cfg.patch, stride=cfg.patch)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        grid: torch.Tensor = self.proj(x)  # (B, 3, H, W) -> (B, D, H/p, W/p)
        return grid.flatten(2).transpose(1, 2)  # (B, N, D), row-major over the grid


class Attention(nn.Module):
    def __init__(self, cfg: ViTConfig) -> None:
        super().__init__()
        self.heads = cfg.heads
        self.qkv = nn.Linear(cfg.dim, 3 * cfg.dim)  # packed [q; k; v] like timm and torchvision
        self.proj = nn.Linear(cfg.dim, cfg.dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, N, D = x.shape
        qkv = self.qkv(x).reshape(B, N, 3, self.heads, D // self.heads)
        q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)  # each (B, heads, N, D/heads)
        y = F.scaled_dot_product_attention(q, k, v)  # (B, heads, N, D/heads)
        out: torch.Tensor = self.proj(y.transpose(1, 2).reshape(B, N, D))
        return out


class Mlp(nn.Module):
    def __init__(self, cfg: ViTConfig) -> None:
        super().__init__()
        hidden = int(cfg.dim * cfg.mlp_ratio)
        self.fc1 = nn.Linear(cfg.dim, hidden)
        self.fc2 = nn.Linear(hidden, cfg.dim)
        self.drop = nn.Dropout(cfg.dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.drop(self.fc2(F.gelu(self.fc1(x))))
        return out


class Block(nn.Module):
    """Pre-norm transformer block; LayerNorm eps 1e-6 as in both reference implementations."""

    def __init__(self, cfg: ViTConfig) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(cfg.dim, eps=1e-6)
        self.attn = Attention(cfg)
        self.norm2 = nn.LayerNorm(cfg.dim, eps=1e-6)
        self.mlp = Mlp(cfg)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.norm1(x))
        out: torch.Tensor = x + self.mlp(self.norm2(x))
        return out


def resize_pos_embed(
    pos_embed: torch.Tensor, old_grid_hw: tuple[int, int], new_grid_hw: tuple[int, int]
) -> torch.Tensor:
    """(1, 1 + gh*gw, D) for old_grid_hw -> (1, 1 + gh'*gw', D); the class slot is kept as is."""
    if tuple(old_grid_hw) == tuple(new_grid_hw):
        return pos_embed
    cls_pos, grid_pos = pos_embed[:, :1], pos_embed[:, 1:]
    D = pos_embed.shape[-1]
    gh, gw = old_grid_hw
    grid = grid_pos.reshape(1, gh, gw, D).permute(0, 3, 1, 2)  # (1, D, gh, gw)
    grid = F.interpolate(grid, size=new_grid_hw, mode="bicubic", align_corners=False)
    grid_pos = grid.permute(0, 2, 3, 1).reshape(1, new_grid_hw[0] * new_grid_hw[1], D)
    return torch.cat([cls_pos, grid_pos], dim=1)


def square_grid(num_patches: int) -> tuple[int, int]:
    """The grid of a square-image checkpoint (224/16 -> 14x14), from its token count."""
    side = math.isqrt(num_patches)
    if side * side != num_patches:
        raise ValueError(f"{num_patches} patch positions do not form a square grid; give the grid")
    return side, side


class ViT(nn.Module):
    """Image (B, 3, H, W) in [0, 1] -> class-token feature (B, D).

    Normalisation by pixel_mean/pixel_std happens inside, so exported models take plain [0, 1]
    pixels; those buffers are not persistent, so the state dict holds only learned weights.
    """

    pixel_mean: torch.Tensor  # buffers, registered below
    pixel_std: torch.Tensor

    def __init__(self, cfg: ViTConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.grid_hw = cfg.grid_hw
        gh, gw = cfg.grid_hw
        self.register_buffer(
            "pixel_mean", torch.tensor(cfg.pixel_mean).view(1, 3, 1, 1), persistent=False
        )
        self.register_buffer(
            "pixel_std", torch.tensor(cfg.pixel_std).view(1, 3, 1, 1), persistent=False
        )
        self.patch_embed = PatchEmbed(cfg)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, cfg.dim))
        self.pos_embed = nn.Parameter(torch.randn(1, 1 + gh * gw, cfg.dim) * 0.02)
        self.pos_drop = nn.Dropout(cfg.dropout)
        self.blocks = nn.Sequential(*[Block(cfg) for _ in range(cfg.depth)])
        self.norm = nn.LayerNorm(cfg.dim, eps=1e-6)
        self.apply(_init_weights)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.tokens(x)[:, 0]  # (B, D): the class token, as in ViT and the paper's heads

    def tokens(self, x: torch.Tensor) -> torch.Tensor:
        """Every output token (B, 1 + N, D): the class token, then the patches row by row."""
        B, _, H, W = x.shape
        if self.cfg.input_norm == "per_image":
            mean = x.mean(dim=(2, 3), keepdim=True)
            x = (x - mean) / (x.std(dim=(2, 3), keepdim=True) + 0.02)
        else:
            x = (x - self.pixel_mean) / self.pixel_std
        if self.cfg.downsample > 1:
            x = F.avg_pool2d(x, self.cfg.downsample)
        tokens = self.patch_embed(x)  # (B, N, D), N = (H/s) * (W/s), s = patch x downsample
        grid_hw = (H // self.cfg.stride, W // self.cfg.stride)
        pos: torch.Tensor = self.pos_embed
        if grid_hw != self.grid_hw:  # an input of another size than configured
            pos = resize_pos_embed(pos, self.grid_hw, grid_hw)
        cls = self.cls_token.expand(B, -1, -1)  # (B, 1, D)
        x = self.pos_drop(torch.cat([cls, tokens], dim=1) + pos)  # (B, 1 + N, D)
        out: torch.Tensor = self.norm(self.blocks(x))
        return out


def _init_weights(m: nn.Module) -> None:
    if isinstance(m, nn.Linear):
        nn.init.trunc_normal_(m.weight, std=0.02)
        nn.init.zeros_(m.bias)
    elif isinstance(m, nn.LayerNorm):
        nn.init.ones_(m.weight)
        nn.init.zeros_(m.bias)
