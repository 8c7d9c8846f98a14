"""The frames' JPEG codec: what the car encodes the server decodes, and bad images are named."""

from __future__ import annotations

import numpy as np
import pytest

from shared import InvalidImage, decode_jpeg, encode_jpeg


def test_round_trip_keeps_size_and_colour_order() -> None:
    image = np.zeros((16, 32, 3), np.uint8)
    image[..., 0] = 220  # red
    back = decode_jpeg(encode_jpeg(image, 90), width=32, height=16)
    assert back.shape == (16, 32, 3)
    assert back[..., 0].mean() > 200 and back[..., 2].mean() < 30


@pytest.mark.parametrize(
    ("data", "reason"),
    [(b"not a jpeg", "bad_jpeg"), (b"\xff\xd8 truncated", "bad_jpeg")],
)
def test_undecodable_bytes_are_named(data: bytes, reason: str) -> None:
    with pytest.raises(InvalidImage) as caught:
        decode_jpeg(data)
    assert caught.value.reason == reason


def test_a_size_other_than_the_frame_says_is_refused() -> None:
    jpeg = encode_jpeg(np.zeros((16, 32, 3), np.uint8), 80)
    with pytest.raises(InvalidImage, match="size_mismatch"):
        decode_jpeg(jpeg, width=64, height=16)


def test_what_cannot_be_encoded_is_refused() -> None:
    with pytest.raises(InvalidImage, match="bad_image"):
        encode_jpeg(np.zeros((16, 32), np.uint8), 80)
    with pytest.raises(ValueError, match="quality"):
        encode_jpeg(np.zeros((16, 32, 3), np.uint8), 0)
