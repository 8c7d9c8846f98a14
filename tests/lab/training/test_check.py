"""The recipe's closed-loop check: a policy drives generated courses, told the oracle's side."""

from __future__ import annotations

import math
from pathlib import Path

import torch

from phone_side.car.policy.checkpoint import Checkpoint, save_checkpoint
from phone_side.car.policy.model import PolicyNet
from phone_side.lab.training.check import check_policy, write_check_scenes
from tests.policy_fixtures import TINY


def constant_policy(path: Path, steering: float) -> Path:
    """A policy that drives with this steering and throttle 0.7 whatever it sees or is told."""
    net = PolicyNet(TINY)
    with torch.no_grad():
        bias = net.action_head.bias.view(3, 2)
        bias[:, 0] = math.atanh(steering)
        bias[:, 1] = math.log(0.7 / 0.3)
    save_checkpoint(path, Checkpoint(TINY, "sim", net.state_dict()))
    return path


def test_a_policy_that_always_turns_one_way_meets_that_wall(tmp_path: Path) -> None:
    scenes = write_check_scenes(tmp_path / "scenes", (("one", 1), ("wide", 1)))
    assert [p.name for p in scenes] == ["train-one-000.json", "train-wide-000.json"]
    results = {}
    for name, steering in (("left", -0.3), ("right", 0.3)):
        model = constant_policy(tmp_path / f"{name}.pt", steering)
        results[name] = check_policy(model, scenes, "sim", 15.0, workers=2)
    for name, got in results.items():
        assert [r.scene for r in got] == [str(p) for p in scenes]  # in the order given
        assert [(r.outcome, r.detail) for r in got] == [("collision", f"wall_{name}")] * 2
