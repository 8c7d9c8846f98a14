"""Label-safe augmentation of (image, label, steering) samples.

A horizontal flip mirrors the scene: the route type swaps LEFT <-> RIGHT and steering changes
sign (throttle is unchanged). Colour jitter leaves labels alone; it helps with the simulator's
dim and glare lighting. The `strong` preset adds what looks may change on a real car: colour
channels swapped (an orange cone becomes a blue one), grey frames, sensor noise and JPEG
artefacts.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from shared import Command


@dataclass(frozen=True)
class AugmentConfig:
    flip_prob: float = 0.5
    brightness: float = 0.3  # multiply by U(1 - b, 1 + b)
    contrast: float = 0.3  # blend with the image mean by U(1 - c, 1 + c)
    color: float = 0.08  # per-channel gain U(1 - s, 1 + s)
    channel_shuffle: float = 0.0  # chance the RGB channels are permuted
    grey: float = 0.0  # chance the frame turns grey
    noise: float = 0.0  # Gaussian sensor noise, sigma up to this (0..255 units)
    jpeg: float = 0.0  # chance of a JPEG round trip at quality 30..90

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


AUGMENT_PRESETS = {
    "basic": AugmentConfig(),
    "strong": AugmentConfig(
        brightness=0.5, contrast=0.4, color=0.15, channel_shuffle=0.5, grey=0.1, noise=6.0,
        jpeg=0.3,
    ),
}  # fmt: skip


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
    x *= gain * gain_rgb
    contrast = rng.uniform(1 - cfg.contrast, 1 + cfg.contrast)
    x = (x - x.mean()) * contrast + x.mean()
    if cfg.channel_shuffle and rng.random() < cfg.channel_shuffle:
        x = x[:, :, rng.permutation(3)]
    if cfg.grey and rng.random() < cfg.grey:
        x = np.repeat(x.mean(axis=2, keepdims=True), 3, axis=2)
    if cfg.noise:
        sigma = np.float32(rng.uniform(0.0, cfg.noise))
        x += (rng.standard_normal(x.shape[:2], dtype=np.float32) * sigma)[..., None]
    jittered: np.ndarray = np.clip(x, 0, 255).astype(np.uint8)
    if cfg.jpeg and rng.random() < cfg.jpeg:
        quality = (cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(30, 91)))
        ok, data = cv2.imencode(".jpg", jittered, quality)
        decoded = cv2.imdecode(data, cv2.IMREAD_COLOR) if ok else None
        if decoded is not None:  # the channel order does not matter for a round trip
            jittered = decoded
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
