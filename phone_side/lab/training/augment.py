"""Label-safe augmentation of (image, label, steering) samples.

A horizontal flip mirrors the scene: the route type swaps LEFT <-> RIGHT and steering changes
sign (throttle is unchanged). Colour jitter leaves labels alone; it helps with the simulator's
dim and glare lighting. The `strong` preset adds what looks may change on a real car: colour
channels swapped (an orange cone becomes a blue one), grey frames, sensor noise and JPEG
artefacts.
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass

import cv2
import numpy as np
import torch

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


_NOISE_FRAMES = 8


@functools.lru_cache(maxsize=2)
def _noise_bank(pixels: int) -> torch.Tensor:
    """A few fixed frames of unit Gaussian noise (K, pixels, 1): drawing fresh noise for every
    frame cost more than the rest of the augmentation; scaled by a random sigma, a few suffice."""
    return torch.randn((_NOISE_FRAMES, pixels, 1), generator=torch.Generator().manual_seed(0))


def colour_matrices(n: int, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """(n, 3, 3) float32: each frame's brightness and channel gains, channel swap and grey as
    one linear map of its RGB row vectors (out = rgb @ M)."""
    gains = rng.uniform(1 - cfg.brightness, 1 + cfg.brightness, (n, 1)) * rng.uniform(
        1 - cfg.color, 1 + cfg.color, (n, 3)
    )
    matrices = np.zeros((n, 3, 3))
    for i in range(n):
        order = rng.permutation(3) if rng.random() < cfg.channel_shuffle else np.arange(3)
        matrices[i, order, np.arange(3)] = gains[i]  # output channel c reads input order[c]
    matrices[rng.random(n) < cfg.grey] @= np.full((3, 3), 1 / 3)
    return matrices.astype(np.float32)


def jitter_colours(
    images_rgb: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator
) -> np.ndarray:
    """Brightness, contrast, per-channel gain, channel swaps, grey, noise and JPEG on a batch
    (B, H, W, 3) uint8, each frame drawn on its own; returns uint8. The pixel arithmetic is a
    few passes over the whole batch in torch: per frame in numpy it cost as much as the
    network's training step."""
    n, h, w, _ = images_rgb.shape
    x = torch.bmm(
        torch.from_numpy(images_rgb).reshape(n, h * w, 3).float(),
        torch.from_numpy(colour_matrices(n, cfg, rng)),
    )
    contrast = torch.from_numpy(
        rng.uniform(1 - cfg.contrast, 1 + cfg.contrast, (n, 1, 1)).astype(np.float32)
    )
    x.mul_(contrast).add_(x.mean(dim=(1, 2), keepdim=True) * (1 - contrast))
    if cfg.noise:
        sigma = rng.uniform(0.0, cfg.noise, (n, 1, 1)).astype(np.float32)
        frames = torch.from_numpy(rng.integers(_NOISE_FRAMES, size=n))
        x.add_(_noise_bank(h * w)[frames] * torch.from_numpy(sigma))
    jittered: np.ndarray = x.clamp_(0, 255).to(torch.uint8).reshape(n, h, w, 3).numpy()
    for i in np.flatnonzero(rng.random(n) < cfg.jpeg):
        quality = (cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(30, 91)))
        ok, data = cv2.imencode(".jpg", jittered[i], quality)
        decoded = cv2.imdecode(data, cv2.IMREAD_COLOR) if ok else None
        if decoded is not None:  # the channel order does not matter for a round trip
            jittered[i] = decoded
    return jittered


# Which of dataset.GEOMETRY_FIELDS change sign in a mirrored scene (all but the distance ahead).
GEOMETRY_MIRROR = np.array([-1.0, -1.0, 1.0, -1.0], np.float32)


def augment_batch(
    images_rgb: np.ndarray,
    labels: list[Command],
    steering: np.ndarray,
    cfg: AugmentConfig,
    rng: np.random.Generator,
    geometry: np.ndarray,
    layout: np.ndarray,
) -> tuple[np.ndarray, list[Command], np.ndarray, np.ndarray, np.ndarray]:
    """Random label-safe augmentations of a batch of training samples, one draw per sample;
    their geometry (B, 4) and layout (B, *LAYOUT_HW) are mirrored with the frames that are
    flipped."""
    images_rgb, labels, steering = images_rgb.copy(), list(labels), steering.copy()
    flipped = np.flatnonzero(rng.random(len(labels)) < cfg.flip_prob)
    for i in flipped:
        images_rgb[i], labels[i], steering[i] = flip_sample(images_rgb[i], labels[i], steering[i])
    geometry, layout = geometry.copy(), layout.copy()
    geometry[flipped] *= GEOMETRY_MIRROR
    layout[flipped] = layout[flipped, :, ::-1]
    return jitter_colours(images_rgb, cfg, rng), labels, steering, geometry, layout
