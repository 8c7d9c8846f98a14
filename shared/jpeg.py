"""The wire's image codec: a Frame carries its picture as JPEG (docs/protocol.md). The car
encodes with `encode_jpeg`; the server decodes with `decode_jpeg`, which applies the checks a
frame's image must pass before any backend sees it. One codec for both sides."""

from __future__ import annotations

import cv2
import numpy as np

JPEG_MAGIC = b"\xff\xd8"


class InvalidImage(ValueError):
    """An image that cannot go on, or come off, the wire; `reason` is the drop counter's label."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


def encode_jpeg(rgb: np.ndarray, quality: int) -> bytes:
    """(H, W, 3) uint8 RGB pixels to JPEG bytes at `quality` (1..100)."""
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise InvalidImage("bad_image", f"expected (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    if not 1 <= quality <= 100:
        raise ValueError(f"JPEG quality must be in 1..100, got {quality}")
    try:
        ok, buffer = cv2.imencode(
            ".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality]
        )
    except cv2.error as err:
        raise InvalidImage("bad_image", f"OpenCV cannot encode it: {err}") from None
    if not ok:
        raise InvalidImage("bad_image", "OpenCV cannot encode it")
    return bytes(buffer.tobytes())


def decode_jpeg(data: bytes, width: int | None = None, height: int | None = None) -> np.ndarray:
    """RGB pixels (height, width, 3) uint8; a given width and height must match the image."""
    if not data.startswith(JPEG_MAGIC):
        raise InvalidImage("bad_jpeg", "no JPEG start-of-image marker")
    bgr = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InvalidImage("bad_jpeg", "OpenCV cannot decode the image")
    if width is not None and height is not None and bgr.shape[:2] != (height, width):
        raise InvalidImage(
            "size_mismatch", f"image is {bgr.shape[1]}x{bgr.shape[0]}, frame says {width}x{height}"
        )
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
