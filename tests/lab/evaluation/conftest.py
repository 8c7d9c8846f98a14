from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def random_policy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An untrained policy of the default size: trials end fast, which is all these need."""
    import torch

    from phone_side.car.policy.checkpoint import Checkpoint, save_checkpoint
    from phone_side.car.policy.model import PolicyNet
    from phone_side.car.policy.vit import SIZES

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("policy") / "random.pt"
    save_checkpoint(path, Checkpoint(SIZES["micro"], "sim", PolicyNet(SIZES["micro"]).state_dict()))
    return path
