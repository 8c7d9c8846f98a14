"""The floor texture (tiles, planks, a checkerboard or plain), generated the same way every time.

TinyRenderer needs textures as files, so it is written to a temporary folder, loaded into the
physics client and the folder is removed again. Walls stay plain: texturing them costs about
1.5 ms a frame, and the doors already give the walls structure.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

from phone_side.lab.sim.bullet import p

FLOOR_TILE_M = 2.0  # one texture image covers 2 m x 2 m (4 x 4 tiles of 0.5 m)
_TILES_RGB = (0.69, 0.65, 0.58)  # the colour the tiles were first drawn in


def floor_image(
    px: int = 128, color: tuple[float, float, float] = _TILES_RGB, pattern: str = "tiles"
) -> np.ndarray:
    """(px, px, 3) uint8 in `color`: tiles (4 x 4 of slightly varying shade, speckle, grout),
    planks (8 boards along x), checker (4 x 4, alternating light and dark) or plain (speckle)."""
    rng = np.random.default_rng(7)
    cell = px // 4
    if pattern == "tiles":
        shades = np.kron(rng.uniform(0.92, 1.06, size=(4, 4)), np.ones((cell, cell)))
    elif pattern == "planks":
        shades = np.repeat(rng.uniform(0.85, 1.1, size=(8, 1)), px // 8, 0) * np.ones((1, px))
    elif pattern == "checker":
        shades = np.kron(0.75 + 0.3 * (np.indices((4, 4)).sum(0) % 2), np.ones((cell, cell)))
    else:
        shades = np.ones((px, px))
    img = np.array(color, np.float32) * 255.0 * shades[..., None]
    img += rng.normal(0.0, 4.0, size=img.shape[:2])[..., None]
    line = np.array(color, np.float32) * 255.0 * 0.6
    width_px = max(1, px // 96)
    for k in range(4 if pattern == "tiles" else 8 if pattern == "planks" else 0):
        step = px // (4 if pattern == "tiles" else 8)
        img[k * step : k * step + width_px] = line
        if pattern == "tiles":
            img[:, k * step : k * step + width_px] = line
    return np.clip(img, 0, 255).astype(np.uint8)


def load_floor_texture(
    client: int, color: tuple[float, float, float] = _TILES_RGB, pattern: str = "tiles"
) -> int:
    """Texture id of the floor image, loaded into `client`."""
    with tempfile.TemporaryDirectory(prefix="codriver-tex-") as tmp:
        path = Path(tmp) / "floor.png"
        Image.fromarray(floor_image(color=color, pattern=pattern)).save(path)
        return int(p.loadTexture(str(path), physicsClientId=client))
