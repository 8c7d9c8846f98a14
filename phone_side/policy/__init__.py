"""The end-to-end driving policy: a ViT with the paper's two heads (V, p).

Public face: `DrivingPolicy.load(path).act(image_rgb, instruction)`.

Names are imported on first use (PEP 562), so importing the package, or its CLI modules for
`codriver-car --help`, does not load torch.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "DEFAULT_MODEL_PATH": "phone_side.policy.inference",
    "DrivingPolicy": "phone_side.policy.inference",
    "PolicyOutput": "phone_side.policy.inference",
    "Checkpoint": "phone_side.policy.checkpoint",
    "CheckpointError": "phone_side.policy.checkpoint",
    "load_checkpoint": "phone_side.policy.checkpoint",
    "save_checkpoint": "phone_side.policy.checkpoint",
    "PolicyNet": "phone_side.policy.model",
    "PretrainedWeightsError": "phone_side.policy.pretrained",
    "load_pretrained": "phone_side.policy.pretrained",
    "read_state_dict": "phone_side.policy.pretrained",
    "SIZES": "phone_side.policy.vit",
    "ViTConfig": "phone_side.policy.vit",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'phone_side.policy' has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)
