"""Camera profiles: how a camera's raw frame becomes the policy's 320x160 input.

The same `apply` runs when training (on the stored raw frames) and when driving (on the live
frame), so the two can never drift apart. A checkpoint records the profile name it was trained
with and the inference wrapper applies it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from shared import CodriverError

POLICY_WIDTH = 320
POLICY_HEIGHT = 160


class CameraProfileError(CodriverError, ValueError):
    """A frame the camera profile cannot take (its size), or an unknown profile name."""


@dataclass(frozen=True)
class CameraProfile:
    """Crop (optional) then resize to (out_height, out_width).

    input_hw: the frame size this camera delivers; None accepts any size (resize only).
    crop_rows / crop_cols: half-open [start, stop) pixel ranges of the raw frame.
    hfov_deg: the raw frame's horizontal field of view, sent with frames to the advisor (with
    the car's mount) so it can measure the floor; None where unknown.
    """

    name: str
    input_hw: tuple[int, int] | None
    crop_rows: tuple[int, int] | None = None
    crop_cols: tuple[int, int] | None = None
    out_height: int = POLICY_HEIGHT
    out_width: int = POLICY_WIDTH
    hfov_deg: float | None = None

    def geometry(self, height_m: float, pitch_deg: float) -> dict[str, float] | None:
        """The wire Frame's `camera` for this camera on a mount; None without a known FOV."""
        if self.hfov_deg is None:
            return None
        return {"hfov_deg": self.hfov_deg, "height_m": height_m, "pitch_deg": pitch_deg}

    def apply(self, image_rgb: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB as the camera gives it -> (out_height, out_width, 3) uint8 RGB."""
        if image_rgb.dtype != np.uint8 or image_rgb.ndim != 3 or image_rgb.shape[2] != 3:
            raise ValueError(
                f"profile {self.name}: image must be (H, W, 3) uint8, "
                f"got {image_rgb.shape} {image_rgb.dtype}"
            )
        if self.input_hw is not None and image_rgb.shape[:2] != self.input_hw:
            raise CameraProfileError(
                f"the camera gives {image_rgb.shape[1]}x{image_rgb.shape[0]} (WxH) frames, but the "
                f"policy's camera profile {self.name!r} takes {self.input_hw[1]}x"
                f"{self.input_hw[0]}: drive a policy trained for this camera (docs/car.md, "
                "camera profiles)"
            )
        image = image_rgb
        if self.crop_rows is not None:
            image = image[self.crop_rows[0] : self.crop_rows[1]]
        if self.crop_cols is not None:
            image = image[:, self.crop_cols[0] : self.crop_cols[1]]
        if image.shape[:2] != (self.out_height, self.out_width):
            image = cv2.resize(
                image, (self.out_width, self.out_height), interpolation=cv2.INTER_AREA
            )
        return np.ascontiguousarray(image)


PROFILES: dict[str, CameraProfile] = {
    # The paper's iPhone ultra-wide camera: 640x480, 101 deg FOV; crop [140:330, 130:510] (a
    # 380x190 window, 2:1) and resize to 320x160.
    "iphone": CameraProfile(
        "iphone", input_hw=(480, 640), crop_rows=(140, 330), crop_cols=(130, 510), hfov_deg=101.0
    ),
    # The simulator renders the policy's input directly: 320x160 RGB, 90 degrees, used as is.
    "sim": CameraProfile("sim", input_hw=(POLICY_HEIGHT, POLICY_WIDTH), hfov_deg=90.0),
    # Already-cropped frames of any size (OpenBot's <n>_crop.jpeg): resize only.
    "resize": CameraProfile("resize", input_hw=None),
}


def get_profile(name: str) -> CameraProfile:
    """The profile called `name`; a ValueError listing the known ones otherwise."""
    try:
        return PROFILES[name]
    except KeyError:
        raise CameraProfileError(
            f"unknown camera profile {name!r}; known: {', '.join(sorted(PROFILES))}"
        ) from None
