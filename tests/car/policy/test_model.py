from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from phone_side.car.policy.model import PolicyNet
from phone_side.car.policy.vit import SIZES, ViT, ViTConfig, resize_pos_embed
from tests.policy_fixtures import TINY


def test_heads_shapes_and_bounds(tiny_net: PolicyNet) -> None:
    with torch.no_grad():
        tiny_net.action_head.bias.fill_(30.0)  # push pre-activations far out
        V, logits = tiny_net(torch.rand(3, 3, 32, 64))
    assert V.shape == (3, 3, 2) and logits.shape == (3, 3)
    assert V[..., 0].abs().max() <= 1.0 and V[..., 1].min() >= 0.0 and V[..., 1].max() <= 1.0


def test_non_square_grid() -> None:
    vit = ViT(ViTConfig(dim=32, depth=1, heads=2, patch=16, image_hw=(160, 320)))
    assert vit.grid_hw == (10, 20) and vit.pos_embed.shape == (1, 1 + 200, 32)
    assert vit(torch.rand(2, 3, 160, 320)).shape == (2, 32)


def test_downsample_takes_the_full_frame_with_a_quarter_of_the_tokens() -> None:
    cfg = ViTConfig(dim=32, depth=1, heads=2, patch=16, image_hw=(160, 320), downsample=2)
    vit = ViT(cfg).eval()
    assert vit.grid_hw == (5, 10) and vit.pos_embed.shape == (1, 1 + 50, 32)
    frame = torch.rand(1, 3, 160, 320)
    pooled = torch.nn.functional.avg_pool2d(frame, 2)  # what the patches see
    undivided = ViT(replace(cfg, downsample=1, image_hw=(80, 160))).eval()
    undivided.load_state_dict(vit.state_dict())
    with torch.no_grad():
        assert torch.allclose(vit(frame), undivided(pooled), atol=1e-5)
    assert SIZES["micro-half"].grid_hw == (5, 10)


def test_downsample_must_divide_the_input() -> None:
    with pytest.raises(ValueError, match="patch x downsample 32"):
        ViTConfig(patch=16, image_hw=(48, 64), downsample=2)
    with pytest.raises(ValueError, match="downsample must be >= 1"):
        ViTConfig(downsample=0)


def test_other_input_size_interpolates_position_embedding() -> None:
    vit = ViT(TINY).eval()
    assert vit(torch.rand(1, 3, 64, 64)).shape == (1, 32)  # 4x4 grid instead of 2x4


def test_resize_pos_embed_keeps_class_slot_and_constant_fields() -> None:
    pos = torch.randn(1, 1 + 14 * 14, 8)
    pos[:, 1:] = 0.25  # a constant field stays constant under interpolation
    out = resize_pos_embed(pos, (14, 14), (10, 20))
    assert out.shape == (1, 201, 8)
    assert torch.equal(out[:, 0], pos[:, 0])
    assert torch.allclose(out[:, 1:], torch.full_like(out[:, 1:], 0.25), atol=1e-6)


def test_base_size_is_vit_b16() -> None:
    with torch.device("meta"):
        net = PolicyNet(SIZES["base"])
    backbone = sum(p.numel() for p in net.backbone.parameters())
    # ViT-B/16 has 85.8M backbone parameters at 224x224 (197 positions); ours has 201 positions
    assert abs(backbone - 85_798_656 - 4 * 768) < 10


def test_a_policy_deciding_from_the_layout_reads_nothing_else() -> None:
    net = PolicyNet(replace(TINY, decide_from="layout"))
    assert net.layout_head is not None
    torch.nn.init.normal_(net.action_head.weight)  # non-zero heads: gradients reach the trunk
    tokens = net.backbone.tokens(torch.rand(2, 3, 32, 64))
    V, logits, layout_logits = net.decide(tokens)
    assert V.shape == (2, 3, 2) and logits.shape == (2, 3)
    assert layout_logits is not None and layout_logits.shape == (2, 8, 3)  # 2x4 patches
    # the decision's error trains its own MLP, never the layout
    V.sum().backward()  # type: ignore[no-untyped-call]  # torch's backward is untyped
    assert all(p.grad is None for p in [*net.backbone.parameters(), *net.layout_head.parameters()])
    assert isinstance(net.trunk, torch.nn.Sequential) and net.trunk[0].weight.grad is not None
    with pytest.raises(ValueError, match=r"takes \(32, 64\)"):
        net(torch.rand(1, 3, 64, 64))
    with pytest.raises(ValueError, match="decide_from"):
        ViTConfig(decide_from="pixels")


def test_the_papers_heads_read_the_class_token(tiny_net: PolicyNet) -> None:
    x = torch.rand(2, 3, 32, 64)
    with torch.no_grad():
        V, logits, layout_logits = tiny_net.decide(tiny_net.backbone.tokens(x))
        assert layout_logits is None and tiny_net.layout_head is None
        assert torch.equal(V, tiny_net(x)[0]) and torch.equal(logits, tiny_net(x)[1])
        assert torch.equal(logits, tiny_net.class_head(tiny_net.backbone(x)))


def test_the_mirrored_decision_is_exactly_symmetric_in_the_layout() -> None:
    torch.manual_seed(0)
    net = PolicyNet(replace(TINY, decide_from="layout"))
    for head in (net.action_head, net.class_head):
        torch.nn.init.normal_(head.weight)
    tokens = torch.randn(2, 1 + 8, TINY.dim)  # the class token, then TINY's 2x4 patches
    patches = tokens[:, 1:].reshape(2, 2, 4, TINY.dim).flip(2).reshape(2, 8, TINY.dim)
    mirrored = torch.cat([tokens[:, :1], patches], dim=1)  # each patch's layout, left for right

    def symmetric() -> bool:
        with torch.no_grad():
            (V, logits, _), (Vm, logits_m, _) = net.decide(tokens), net.decide(mirrored)
        swapped = Vm[:, [2, 1, 0]] * torch.tensor([-1.0, 1.0])  # LEFT seen is RIGHT mirrored
        return torch.allclose(V, swapped, atol=1e-6) and torch.allclose(
            logits, logits_m[:, [2, 1, 0]], atol=1e-6
        )

    assert not symmetric(), "the heads alone are not symmetric, so the test can fail"
    net.mirror_decision = True
    assert symmetric()
