from __future__ import annotations

import numpy as np
import pytest

from phone_side.car.camera_profiles import PROFILES, get_profile


def test_iphone_crops_the_papers_window() -> None:
    raw = np.zeros((480, 640, 3), np.uint8)
    raw[140:330, 130:510] = 200  # exactly the paper's crop window
    out = PROFILES["iphone"].apply(raw)
    assert out.shape == (160, 320, 3) and out.dtype == np.uint8
    assert (out == 200).all()  # nothing outside the window leaks in


def test_iphone_keeps_orientation() -> None:
    raw = np.zeros((480, 640, 3), np.uint8)
    raw[140:235, 130:320, 0] = 255  # top-left quarter of the window, red
    out = PROFILES["iphone"].apply(raw)
    assert out[:70, :150, 0].min() == 255 and out[90:, 170:, 0].max() == 0


def test_sim_is_identity() -> None:
    image = np.random.default_rng(0).integers(0, 256, (160, 320, 3), np.uint8)
    assert np.array_equal(PROFILES["sim"].apply(image), image)


def test_resize_accepts_any_size() -> None:
    assert PROFILES["resize"].apply(np.zeros((96, 256, 3), np.uint8)).shape == (160, 320, 3)


@pytest.mark.parametrize(
    ("name", "image"),
    [
        ("iphone", np.zeros((160, 320, 3), np.uint8)),
        ("sim", np.zeros((480, 640, 3), np.uint8)),
        ("sim", np.zeros((160, 320), np.uint8)),
    ],
)
def test_wrong_input_is_refused(name: str, image: np.ndarray) -> None:
    with pytest.raises(ValueError, match=name):
        PROFILES[name].apply(image)


def test_unknown_profile_lists_known() -> None:
    with pytest.raises(ValueError, match="iphone"):
        get_profile("gopro")
