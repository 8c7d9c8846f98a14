"""The floor texture (linoleum tiles), generated the same way every time.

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


def floor_image(px: int = 128) -> np.ndarray:
    """(px, px, 3) uint8: 4 x 4 tiles of slightly varying shade, speckle, grout lines."""
    rng = np.random.default_rng(7)
    tile_px = px // 4
    shades = np.repeat(np.repeat(rng.uniform(0.92, 1.06, size=(4, 4)), tile_px, 0), tile_px, 1)
    img = np.array([176, 166, 148], np.float32) * shades[..., None]
    img += rng.normal(0.0, 4.0, size=img.shape[:2])[..., None]
    grout_px = max(1, px // 96)
    for k in range(4):
        img[k * tile_px : k * tile_px + grout_px] = (105, 100, 95)
        img[:, k * tile_px : k * tile_px + grout_px] = (105, 100, 95)
    return np.clip(img, 0, 255).astype(np.uint8)


def load_floor_texture(client: int) -> int:
    """Texture id of the floor image, loaded into `client`."""
    with tempfile.TemporaryDirectory(prefix="codriver-tex-") as tmp:
        path = Path(tmp) / "floor.png"
        Image.fromarray(floor_image()).save(path)
        return int(p.loadTexture(str(path), physicsClientId=client))
