"""JPEG decoding with the checks a frame must pass before any backend sees it."""

from __future__ import annotations

import cv2
import numpy as np

JPEG_MAGIC = b"\xff\xd8"


class InvalidImage(ValueError):
    """The frame's image is unusable; `reason` is the drop counter's label."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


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


def encode_jpeg(rgb: np.ndarray, quality: int = 85) -> bytes:
    """RGB pixels to JPEG bytes (tests, the bench and the HTTP advise path use it)."""
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    ok, buffer = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise InvalidImage("bad_jpeg", "OpenCV cannot encode the image")
    return buffer.tobytes()
