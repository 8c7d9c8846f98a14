"""The policy checkpoint: one torch.save'd dict of plain types, read with weights_only=True.

    {
      "format": "codriver-policy", "version": 1,
      "model": ViTConfig.to_dict(),          # backbone shape, input size, pixels, heads
      "camera_profile": "sim",               # name in phone_side.car.camera_profiles.PROFILES
      "train": {...},                        # the TrainConfig used (empty if not trained here)
      "metrics": {...},                      # offline validation metrics at save time
      "state_dict": PolicyNet.state_dict(),  # backbone.* (timm names), the heads (model.py)
    }

weights_only=True means loading never runs code from the file (no pickle of arbitrary objects).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from phone_side.car.camera_profiles import get_profile
from phone_side.car.policy.files import CheckpointError
from phone_side.car.policy.model import PolicyNet
from phone_side.car.policy.vit import ViTConfig

FORMAT_NAME = "codriver-policy"
FORMAT_VERSION = 1


@dataclass
class Checkpoint:
    model_config: ViTConfig
    camera_profile: str
    state_dict: dict[str, torch.Tensor]
    train: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)

    def build(self) -> PolicyNet:
        """A PolicyNet with these weights, in eval mode."""
        net = PolicyNet(self.model_config)
        result = net.load_state_dict(self.state_dict, strict=False)
        if result.missing_keys or result.unexpected_keys:
            raise CheckpointError(
                f"weights do not fit the model: missing {result.missing_keys}, "
                f"unexpected {result.unexpected_keys}"
            )
        return net.train(False)


def save_checkpoint(path: str | Path, ckpt: Checkpoint) -> None:
    """Write atomically (temp file + rename) so a crash never leaves a half-written model."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # A JSON round trip keeps the metadata to plain types that weights_only loading accepts.
    meta = json.loads(
        json.dumps(
            {
                "model": ckpt.model_config.to_dict(),
                "camera_profile": ckpt.camera_profile,
                "train": ckpt.train,
                "metrics": ckpt.metrics,
            }
        )
    )
    data = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        **meta,
        "state_dict": {k: v.detach().cpu().contiguous() for k, v in ckpt.state_dict.items()},
    }
    tmp = path.with_name(path.name + ".tmp")
    torch.save(data, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: str | Path) -> Checkpoint:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"policy checkpoint not found: {path}")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many types for a damaged file; all mean "corrupt"
        raise CheckpointError(f"corrupt policy checkpoint {path}: {e}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT_NAME:
        raise CheckpointError(f"{path} is not a {FORMAT_NAME} checkpoint")
    if data.get("version") != FORMAT_VERSION:
        raise CheckpointError(f"{path}: unsupported checkpoint version {data.get('version')!r}")
    try:
        cfg = ViTConfig.from_dict(data["model"])
        profile = str(data["camera_profile"])
        get_profile(profile)
        return Checkpoint(
            model_config=cfg,
            camera_profile=profile,
            state_dict=dict(data["state_dict"]),
            train=dict(data.get("train") or {}),
            metrics=dict(data.get("metrics") or {}),
        )
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"{path}: bad checkpoint field: {e}") from None
