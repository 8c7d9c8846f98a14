from __future__ import annotations

from pathlib import Path

import pytest
import torch

from phone_side.car.policy.checkpoint import (
    Checkpoint,
    load_checkpoint,
    save_checkpoint,
)
from phone_side.car.policy.files import CheckpointError
from phone_side.car.policy.inference import DrivingPolicy
from phone_side.car.policy.model import PolicyNet
from tests.policy_fixtures import TINY


def _save(path: Path, net: PolicyNet, profile: str = "sim") -> None:
    save_checkpoint(
        path,
        Checkpoint(TINY, profile, net.state_dict(), train={"k": 0.5}, metrics={"class_acc": 0.9}),
    )


def test_round_trip(tmp_path: Path, tiny_net: PolicyNet) -> None:
    path = tmp_path / "m.pt"
    _save(path, tiny_net, profile="iphone")
    ckpt = load_checkpoint(path)
    assert ckpt.model_config == TINY and ckpt.camera_profile == "iphone"
    assert ckpt.train == {"k": 0.5} and ckpt.metrics == {"class_acc": 0.9}
    x = torch.rand(2, 3, 32, 64)
    with torch.no_grad():
        for a, b in zip(tiny_net(x), ckpt.build()(x), strict=True):
            assert torch.equal(a, b)
    assert DrivingPolicy.load(path).profile.name == "iphone"


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "none.pt")


def test_corrupt_file(tmp_path: Path) -> None:
    path = tmp_path / "bad.pt"
    path.write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(path)


def test_foreign_file(tmp_path: Path) -> None:
    path = tmp_path / "sd.pt"
    torch.save({"weight": torch.zeros(1)}, path)
    with pytest.raises(CheckpointError, match="not a codriver-policy"):
        load_checkpoint(path)


def test_weights_that_do_not_fit(tmp_path: Path, tiny_net: PolicyNet) -> None:
    path = tmp_path / "m.pt"
    sd = tiny_net.state_dict()
    del sd["class_head.bias"]
    save_checkpoint(path, Checkpoint(TINY, "sim", sd))
    with pytest.raises(CheckpointError, match=r"class_head\.bias"):
        load_checkpoint(path).build()
