from __future__ import annotations

import math

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from phone_side.lab.training.augment import (
    AugmentConfig,
    augment_batch,
    flip_sample,
    jitter_colours,
)
from phone_side.lab.training.loss import (
    centre_loss,
    geometry_loss,
    layout_loss,
    layout_shares,
    policy_loss,
)
from shared import Command


def test_loss_matches_hand_computation() -> None:
    # two samples; V rows LEFT, MIDDLE, RIGHT; columns steering, throttle
    V = torch.tensor(
        [
            [[-0.5, 0.4], [0.0, 0.9], [0.5, 0.1]],
            [[0.2, 0.3], [0.1, 0.6], [0.7, 0.8]],
        ]
    )
    logits = torch.tensor([[1.0, 0.0, -1.0], [0.0, 0.0, 2.0]])
    label = torch.tensor([0, 2])  # LEFT, RIGHT
    y_s, y_t = torch.tensor([-0.3, 0.9]), torch.tensor([0.5, 0.6])
    k = 0.7

    def log_p(row: list[float], c: int) -> float:
        return row[c] - math.log(sum(math.exp(v) for v in row))

    l0 = (-0.5 + 0.3) ** 2 + (0.4 - 0.5) ** 2 - k * log_p([1.0, 0.0, -1.0], 0)
    l1 = (0.7 - 0.9) ** 2 + (0.8 - 0.6) ** 2 - k * log_p([0.0, 0.0, 2.0], 2)
    loss, parts = policy_loss(V, logits, label, y_s, y_t, k)
    assert math.isclose(float(loss), (l0 + l1) / 2, rel_tol=1e-6)
    assert math.isclose(float(parts["steer_mse"]), ((-0.2) ** 2 + (-0.2) ** 2) / 2, rel_tol=1e-5)


def test_loss_trains_only_the_labelled_row() -> None:
    V = torch.zeros(1, 3, 2, requires_grad=True)
    loss, _ = policy_loss(
        V, torch.zeros(1, 3), torch.tensor([1]), torch.tensor([0.5]), torch.tensor([0.5]), 1.0
    )
    loss.backward()
    assert V.grad is not None
    assert V.grad[0, 1].abs().sum() > 0 and V.grad[0, [0, 2]].abs().sum() == 0


@settings(max_examples=30, deadline=None)
@given(
    label=st.sampled_from(list(Command)),
    steering=st.floats(-1, 1),
    seed=st.integers(0, 2**16),
)
def test_flip_keeps_labels_consistent(label: Command, steering: float, seed: int) -> None:
    image = np.random.default_rng(seed).integers(0, 256, (8, 16, 3), np.uint8)
    flipped, label_f, steering_f = flip_sample(image, label, steering)
    assert np.array_equal(flipped, image[:, ::-1])
    assert label_f == label.mirrored() and steering_f == -steering
    assert {label, label_f} in ({Command.LEFT, Command.RIGHT}, {Command.MIDDLE})
    back = flip_sample(flipped, label_f, steering_f)
    assert np.array_equal(back[0], image) and back[1] == label and back[2] == steering


def test_centre_loss_trains_the_middle_row_on_the_other_labels_only() -> None:
    V = torch.zeros(4, 3, 2, requires_grad=True)
    label = torch.tensor([0, 1, 2, 2])  # LEFT, MIDDLE, RIGHT, RIGHT without geometry
    target = torch.tensor([[0.5, 0.6], [0.3, 0.6], [-0.2, 0.7], [float("nan")] * 2])
    loss = centre_loss(V, label, target)
    assert math.isclose(loss.item(), (0.25 + 0.36 + 0.04 + 0.49) / 4, rel_tol=1e-6)
    loss.backward()
    assert V.grad is not None
    assert V.grad[[0, 2], 1].abs().sum() > 0  # the MIDDLE row of the LEFT and RIGHT frames
    assert V.grad[:, [0, 2]].abs().sum() == 0 and not V.grad[[1, 3]].any()
    assert centre_loss(V, label[[1, 3]], target[[1, 3]]).item() == 0.0


def test_geometry_loss_skips_unknown_rows() -> None:
    target = torch.tensor([[0.4, 0.0, 1.5, 0.0], [float("nan")] * 4])
    predicted = torch.zeros(2, 4, requires_grad=True)
    loss = geometry_loss(predicted, target)
    assert math.isclose(loss.item(), (1.0 + 1.0) / 4)  # one known row, in GEOMETRY_SCALE
    loss.backward()
    assert predicted.grad is not None and not predicted.grad[1].any()
    assert float(geometry_loss(predicted, target[1:].repeat(2, 1))) == 0.0


def test_layout_shares_follow_the_token_order() -> None:
    layout = torch.zeros(1, 4, 8, dtype=torch.int64)  # floor, with ...
    layout[0, :2, 6:] = 2  # ... an obstacle filling the top right patch of a 2x4 grid
    layout[0, 2:, 0] = 1  # ... and half the bottom left one wall
    share = layout_shares(layout, 3, (2, 4))
    assert share.shape == (1, 8, 3) and torch.allclose(share.sum(-1), torch.ones(1, 8))
    assert share[0, 3].tolist() == [0.0, 0.0, 1.0]  # row 0, column 3
    assert share[0, 4].tolist() == [0.5, 0.5, 0.0]  # row 1, column 0
    assert share[0, 0].tolist() == [1.0, 0.0, 0.0]


def test_layout_loss_skips_unknown_frames() -> None:
    layout = torch.zeros(2, 4, 8, dtype=torch.int64)
    layout[1] = -1  # a car's route: no layout
    logits = torch.zeros(2, 8, 3, requires_grad=True)
    loss = layout_loss(logits, layout, (2, 4))
    assert math.isclose(loss.item(), math.log(3), rel_tol=1e-6)  # uniform guesses, known frame
    loss.backward()
    assert logits.grad is not None and not logits.grad[1].any() and logits.grad[0].any()
    confident = torch.zeros(1, 8, 3)
    confident[..., 0] = 20.0  # sure of floor everywhere, and right
    assert layout_loss(confident, layout[:1], (2, 4)).item() < 1e-6
    assert float(layout_loss(logits, layout[1:].repeat(2, 1, 1), (2, 4))) == 0.0


def test_augment_flip_always_and_never() -> None:
    image = np.zeros((8, 16, 3), np.uint8)
    image[:, :4] = 255  # bright on the left
    rng = np.random.default_rng(0)
    no_jitter = {"brightness": 0.0, "contrast": 0.0, "color": 0.0}
    batch, steering = np.stack([image, image]), np.array([-0.4, 0.2], np.float32)
    labels = [Command.LEFT, Command.MIDDLE]
    # offset, heading, distance ahead, group across: a mirror keeps only the distance
    geometry = np.array([[0.3, 0.1, 2.0, -0.4], [-0.2, 0.0, 4.0, 0.0]], np.float32)
    layout = np.zeros((2, 4, 8), np.uint8)
    layout[:, :, :2] = 2  # an obstacle on the left
    out, flipped, s, g, lay = augment_batch(
        batch, labels, steering, AugmentConfig(flip_prob=1.0, **no_jitter), rng, geometry, layout
    )
    assert flipped == [Command.RIGHT, Command.MIDDLE] and np.allclose(s, [0.4, -0.2])
    assert out[:, :, -4:].min() == 255 and out[:, :, :4].max() == 0
    assert np.allclose(g, [[-0.3, -0.1, 2.0, 0.4], [0.2, 0.0, 4.0, 0.0]])
    assert lay[:, :, -2:].min() == 2 and lay[:, :, :-2].max() == 0
    out, kept, s, g, lay = augment_batch(
        batch, labels, steering, AugmentConfig(flip_prob=0.0, **no_jitter), rng, geometry, layout
    )
    assert kept == labels and np.allclose(s, steering) and np.array_equal(out, batch)
    assert np.array_equal(g, geometry) and np.array_equal(lay, layout)
    assert batch[:, :, :4].min() == 255  # the caller's arrays are left alone
    assert geometry[0, 0] == np.float32(0.3)


def test_jitter_stays_uint8_and_changes_brightness() -> None:
    image = np.full((8, 8, 3), 128, np.uint8)
    rng = np.random.default_rng(1)
    outs = jitter_colours(np.stack([image] * 20), AugmentConfig(), rng)
    assert outs.dtype == np.uint8 and outs.shape == (20, *image.shape)
    assert len({int(o.mean()) for o in outs}) > 5  # each frame drew its own


def test_strong_augment_swaps_channels_greys_and_adds_noise() -> None:
    from phone_side.lab.training.augment import AUGMENT_PRESETS

    image = np.zeros((16, 32, 3), np.uint8)
    image[..., 0] = 200  # a red frame
    rng = np.random.default_rng(0)
    outs = jitter_colours(np.stack([image] * 60), AUGMENT_PRESETS["strong"], rng)
    assert outs.dtype == np.uint8 and outs.shape == (60, *image.shape)
    dominant = {int(o.reshape(-1, 3).mean(0).argmax()) for o in outs}
    assert dominant == {0, 1, 2}  # red became green and blue in some frames
    assert any(np.ptp(o.reshape(-1, 3).mean(0)) < 3 for o in outs)  # and grey in some
    assert any(o[..., 0].std() > 1 for o in outs)  # sensor noise
    # the basic preset keeps the old behaviour: the hue stays
    basic = jitter_colours(np.stack([image] * 20), AugmentConfig(), rng)
    assert {int(o.reshape(-1, 3).mean(0).argmax()) for o in basic} == {0}


def test_per_image_normalisation_sees_dim_light_as_normal() -> None:
    from dataclasses import replace

    from phone_side.car.policy.model import PolicyNet, to_input
    from phone_side.car.policy.vit import ViTConfig

    torch.manual_seed(0)
    cfg = ViTConfig(dim=32, depth=1, heads=2, image_hw=(32, 64))
    rng = np.random.default_rng(0)
    bright = torch.from_numpy(rng.integers(60, 250, (1, 32, 64, 3), dtype=np.uint8))
    dim = (bright.float() * 0.45).round().to(torch.uint8)  # the simulator's dim preset
    for norm, close in (("per_image", True), ("fixed", False)):
        torch.manual_seed(0)
        net = PolicyNet(replace(cfg, input_norm=norm)).eval()
        for head in (net.action_head, net.class_head):
            torch.nn.init.normal_(head.weight, std=0.5)
        with torch.no_grad():
            a, b = net(to_input(bright))[1], net(to_input(dim))[1]
        assert torch.allclose(a, b, atol=0.05) is close
