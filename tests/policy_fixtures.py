"""Small synthetic datasets and tiny models, so the policy tests (car and lab) stay fast on two
CPU cores; a plugin of the root conftest."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from phone_side.car.dataset import LAYOUT_CLASSES, RouteWriter
from phone_side.car.policy.model import PolicyNet
from phone_side.car.policy.vit import ViTConfig
from shared import Command

TINY = ViTConfig(dim=32, depth=1, heads=2, patch=16, image_hw=(32, 64))


def synthetic_frame(label: Command, step: int, steps: int) -> np.ndarray:
    """A 160x320 hallway-ish frame whose orange block drifts to the side the route passes."""
    image = np.full((160, 320, 3), 70, np.uint8)
    image[100:] = 40  # floor
    x = int(160 + (label.row - 1) * 100 * step / max(steps, 1))
    image[50:110, x - 12 : x + 12] = (255, 120, 0)
    return image


def synthetic_layout(label: Command, step: int, steps: int) -> np.ndarray:
    """synthetic_frame's layout: wall above row 100, floor below, the block an obstacle."""
    layout = np.full((20, 40), LAYOUT_CLASSES.index("wall"), np.uint8)
    layout[13:] = LAYOUT_CLASSES.index("floor")
    x = int(160 + (label.row - 1) * 100 * step / max(steps, 1)) // 8
    layout[6:14, x - 1 : x + 2] = LAYOUT_CLASSES.index("obstacle")
    return layout


def write_synthetic_dataset(
    root: Path, routes: int = 6, frames: int = 5, geometry: bool = False, layout: bool = False
) -> Path:
    """`routes` complete routes cycling LEFT, MIDDLE, RIGHT, each `frames` long; with geometry
    and layout, every frame records a made-up place in the scene and what its cells show (as
    the simulator's routes do)."""
    for i in range(routes):
        label = Command.from_row(i % 3)
        with RouteWriter(root, f"r{i:03d}", label=label, source="test", camera_profile="sim") as w:
            for t in range(frames):
                steering = (label.row - 1) * 0.5 * (1 - t / frames)
                place = (0.1 * (label.row - 1), -steering / 4, 4.0 - t, 0.0) if geometry else None
                cells = synthetic_layout(label, t, frames) if layout else None
                image = synthetic_frame(label, t, frames)
                w.add(image, 1 + t * 33_000_000, steering, 0.6, place, cells)
    return root


@pytest.fixture
def dataset_dir(tmp_path: Path) -> Path:
    return write_synthetic_dataset(tmp_path / "data")


@pytest.fixture
def tiny_net() -> PolicyNet:
    import torch

    torch.manual_seed(0)
    net = PolicyNet(TINY)
    for head in (net.action_head, net.class_head):  # non-zero heads make outputs informative
        torch.nn.init.normal_(head.weight, std=0.5)
        torch.nn.init.normal_(head.bias, std=0.5)
    return net.eval()


@pytest.fixture(scope="session")
def random_policy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An untrained policy of the default size: closed-loop trials end fast, which is all the
    evaluation and the wait rounds' tests need."""
    import torch

    from phone_side.car.policy.checkpoint import Checkpoint, save_checkpoint
    from phone_side.car.policy.vit import SIZES

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("policy") / "random.pt"
    save_checkpoint(path, Checkpoint(SIZES["micro"], "sim", PolicyNet(SIZES["micro"]).state_dict()))
    return path
