"""Both reference weight formats, written here with their real key names and random values.

Names follow torchvision's `VisionTransformer` (conv_proj, class_token, encoder.pos_embedding,
encoder.layers.encoder_layer_N.{ln_1, self_attention.in_proj_*, self_attention.out_proj, ln_2,
mlp.0, mlp.3}, encoder.ln, heads.head) and timm's `vit_base_patch16_224` (patch_embed.proj,
cls_token, pos_embed, blocks.N.{norm1, attn.qkv, attn.proj, norm2, mlp.fc1, mlp.fc2}, norm, head).
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from phone_side.car.policy.model import PolicyNet
from phone_side.car.policy.vit import SIZES, ViTConfig
from phone_side.lab.training.pretrained import (
    PretrainedWeightsError,
    load_pretrained,
    read_state_dict,
    to_backbone_names,
)

DIM, DEPTH, MLP, GRID = 32, 2, 128, 14  # ViT-B/16 would be 768, 12, 3072, 14 (224 / 16)


def torchvision_state_dict(dim: int, depth: int, mlp: int, grid: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)

    def r(*shape: int) -> torch.Tensor:
        return torch.randn(*shape, generator=g)

    sd = {
        "class_token": r(1, 1, dim),
        "conv_proj.weight": r(dim, 3, 16, 16),
        "conv_proj.bias": r(dim),
        "encoder.pos_embedding": r(1, 1 + grid * grid, dim),
        "encoder.ln.weight": r(dim),
        "encoder.ln.bias": r(dim),
        "heads.head.weight": r(1000, dim),
        "heads.head.bias": r(1000),
    }
    for i in range(depth):
        p = f"encoder.layers.encoder_layer_{i}."
        sd |= {
            p + "ln_1.weight": r(dim),
            p + "ln_1.bias": r(dim),
            p + "self_attention.in_proj_weight": r(3 * dim, dim),
            p + "self_attention.in_proj_bias": r(3 * dim),
            p + "self_attention.out_proj.weight": r(dim, dim),
            p + "self_attention.out_proj.bias": r(dim),
            p + "ln_2.weight": r(dim),
            p + "ln_2.bias": r(dim),
            p + "mlp.0.weight": r(mlp, dim),
            p + "mlp.0.bias": r(mlp),
            p + "mlp.3.weight": r(dim, mlp),
            p + "mlp.3.bias": r(dim),
        }
    return sd


def timm_state_dict(dim: int, depth: int, mlp: int, grid: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(1)

    def r(*shape: int) -> torch.Tensor:
        return torch.randn(*shape, generator=g)

    sd = {
        "cls_token": r(1, 1, dim),
        "pos_embed": r(1, 1 + grid * grid, dim),
        "patch_embed.proj.weight": r(dim, 3, 16, 16),
        "patch_embed.proj.bias": r(dim),
        "norm.weight": r(dim),
        "norm.bias": r(dim),
        "head.weight": r(1000, dim),
        "head.bias": r(1000),
    }
    for i in range(depth):
        p = f"blocks.{i}."
        sd |= {
            p + "norm1.weight": r(dim),
            p + "norm1.bias": r(dim),
            p + "attn.qkv.weight": r(3 * dim, dim),
            p + "attn.qkv.bias": r(3 * dim),
            p + "attn.proj.weight": r(dim, dim),
            p + "attn.proj.bias": r(dim),
            p + "norm2.weight": r(dim),
            p + "norm2.bias": r(dim),
            p + "mlp.fc1.weight": r(mlp, dim),
            p + "mlp.fc1.bias": r(mlp),
            p + "mlp.fc2.weight": r(dim, mlp),
            p + "mlp.fc2.bias": r(dim),
        }
    return sd


def _net() -> PolicyNet:
    return PolicyNet(ViTConfig(dim=DIM, depth=DEPTH, heads=2, image_hw=(160, 320)))


@pytest.mark.parametrize("fmt", ["torchvision", "timm"])
def test_loads_from_file_and_interpolates(tmp_path: Path, fmt: str) -> None:
    make = torchvision_state_dict if fmt == "torchvision" else timm_state_dict
    sd = make(DIM, DEPTH, MLP, GRID)
    path = tmp_path / f"{fmt}.pth"
    torch.save(sd, path)
    net = _net()
    assert load_pretrained(net.backbone, read_state_dict(path)) == fmt
    own = net.backbone.state_dict()
    qkv = "self_attention.in_proj_weight" if fmt == "torchvision" else "attn.qkv.weight"
    src_qkv = sd[
        "encoder.layers.encoder_layer_1." + qkv if fmt == "torchvision" else "blocks.1." + qkv
    ]
    assert torch.equal(own["blocks.1.attn.qkv.weight"], src_qkv)
    src_cls = sd["class_token" if fmt == "torchvision" else "cls_token"]
    assert torch.equal(own["cls_token"], src_cls)
    assert own["pos_embed"].shape == (1, 1 + 10 * 20, DIM)  # 14x14 -> 10x20 for 320x160
    src_pos = sd["encoder.pos_embedding" if fmt == "torchvision" else "pos_embed"]
    assert torch.equal(own["pos_embed"][:, 0], src_pos[:, 0])
    assert net(torch.rand(1, 3, 160, 320))[0].shape == (1, 3, 2)


def test_both_formats_give_the_same_network() -> None:
    tv = torchvision_state_dict(DIM, DEPTH, MLP, GRID)
    renamed, unknown = to_backbone_names(tv, "torchvision")
    assert unknown == []
    a, b = _net(), _net()
    load_pretrained(a.backbone, tv)
    load_pretrained(b.backbone, {**renamed, "head.weight": torch.zeros(1000, DIM)})
    x = torch.rand(1, 3, 160, 320)
    with torch.no_grad():
        assert torch.allclose(a.backbone(x), b.backbone(x), atol=1e-6)


def test_legacy_torchvision_mlp_names() -> None:
    sd = torchvision_state_dict(DIM, 1, MLP, GRID)
    for i, new in ((1, "0"), (2, "3")):
        for kind in ("weight", "bias"):
            old_key = f"encoder.layers.encoder_layer_0.mlp.{new}.{kind}"
            sd[f"encoder.layers.encoder_layer_0.mlp.linear_{i}.{kind}"] = sd.pop(old_key)
    net = PolicyNet(ViTConfig(dim=DIM, depth=1, heads=2))
    assert load_pretrained(net.backbone, sd) == "torchvision"


def test_error_names_missing_and_unexpected_keys() -> None:
    sd = timm_state_dict(DIM, DEPTH, MLP, GRID)
    del sd["blocks.0.attn.proj.weight"]
    sd["blocks.0.attn.rel_pos"] = torch.zeros(3)
    with pytest.raises(PretrainedWeightsError) as err:
        load_pretrained(_net().backbone, sd)
    assert "blocks.0.attn.proj.weight" in str(err.value)
    assert "blocks.0.attn.rel_pos" in str(err.value)


def test_error_names_depth_and_shape_mismatch() -> None:
    sd = torchvision_state_dict(48, 3, MLP, GRID)  # wider and deeper than the model
    with pytest.raises(PretrainedWeightsError) as err:
        load_pretrained(_net().backbone, sd)
    msg = str(err.value)
    assert "encoder.layers.encoder_layer_2" in msg or "blocks.2" in msg
    assert "cls_token: file (1, 1, 48) vs model (1, 1, 32)" in msg


def test_unknown_format() -> None:
    with pytest.raises(PretrainedWeightsError, match="neither"):
        load_pretrained(_net().backbone, {"fc.weight": torch.zeros(1)})


@pytest.mark.parametrize("fmt", ["torchvision", "timm"])
def test_vit_b16_names_and_shapes_fit_the_base_size(fmt: str) -> None:
    """Real ViT-B/16 shapes, checked on the meta device so no 86M-parameter tensors exist."""
    make = torchvision_state_dict if fmt == "torchvision" else timm_state_dict
    with torch.device("meta"):
        sd = make(768, 12, 3072, 14)
        backbone = PolicyNet(SIZES["base"]).backbone
    renamed, unknown = to_backbone_names(sd, fmt)
    own = backbone.state_dict()
    assert unknown == []
    assert set(renamed) == set(own)
    for key, value in renamed.items():
        if key != "pos_embed":  # 197 positions in the file, 201 (1 + 10x20) in the model
            assert value.shape == own[key].shape, key
