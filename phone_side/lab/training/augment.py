"""Label-safe augmentation of (image, label, steering) samples.

A horizontal flip mirrors the scene: the route type swaps LEFT <-> RIGHT and steering changes
sign (throttle is unchanged). Colour jitter leaves labels alone; it helps with the simulator's
dim and glare lighting.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from shared import Command


@dataclass(frozen=True)
class AugmentConfig:
    flip_prob: float = 0.5
    brightness: float = 0.3  # multiply by U(1 - b, 1 + b)
    contrast: float = 0.3  # blend with the image mean by U(1 - c, 1 + c)
    color: float = 0.08  # per-channel gain U(1 - s, 1 + s)

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def flip_sample(
    image_rgb: np.ndarray, label: Command, steering: float
) -> tuple[np.ndarray, Command, float]:
    """The mirrored sample: image flipped left-right, label mirrored, steering negated."""
    return np.ascontiguousarray(image_rgb[:, ::-1]), label.mirrored(), -steering


def jitter_colour(
    image_rgb: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator
) -> np.ndarray:
    """Brightness, contrast and per-channel gain on (H, W, 3) uint8; returns uint8."""
    x = image_rgb.astype(np.float32)
    gain = rng.uniform(1 - cfg.brightness, 1 + cfg.brightness)
    gain_rgb = rng.uniform(1 - cfg.color, 1 + cfg.color, size=3).astype(np.float32)
    x = x * (gain * gain_rgb)
    contrast = rng.uniform(1 - cfg.contrast, 1 + cfg.contrast)
    x = (x - x.mean()) * contrast + x.mean()
    jittered: np.ndarray = np.clip(x, 0, 255).astype(np.uint8)
    return jittered


def augment(
    image_rgb: np.ndarray,
    label: Command,
    steering: float,
    cfg: AugmentConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, Command, float]:
    """One random label-safe augmentation of a training sample."""
    if rng.random() < cfg.flip_prob:
        image_rgb, label, steering = flip_sample(image_rgb, label, steering)
    return jitter_colour(image_rgb, cfg, rng), label, steering
