"""The car's forward camera: TinyRenderer on the CPU plus lighting presets.

Lighting is partly the renderer's own light model and partly a cheap, deterministic image
post-process (dimming; glare and haze around the bright end window), because TinyRenderer has
no bloom. "backlight" recreates the paper's failure case: strong light from ahead and floor
reflections.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from phone_side.lab.sim.bullet import p
from phone_side.lab.sim.car import CAR, CarSpec

_NEAR_M = 0.03
_FAR_M = 40.0
_CEILING_RGB = np.array([205, 205, 200], np.uint8)  # where nothing was drawn
_SKY_DEPTH = 0.99999  # depth-buffer value of the far plane (just below 1.0 in float32)


@dataclass(frozen=True)
class Lighting:
    light_direction: tuple[float, float, float]  # towards the light
    ambient: float
    diffuse: float
    specular: float
    gain: float = 1.0  # multiplies the image (dim light, under-exposure)
    glare: float = 0.0  # strength of the glow around the window and its floor reflection


LIGHTING = {
    "normal": Lighting((-2.0, 1.0, 5.0), ambient=0.62, diffuse=0.45, specular=0.05),
    "dim": Lighting((-2.0, 1.0, 5.0), ambient=0.4, diffuse=0.3, specular=0.02, gain=0.45),
    "backlight": Lighting((6.0, 0.0, 1.5), ambient=0.45, diffuse=0.5, specular=0.9, glare=0.7),
}


class Camera:
    """Renders (height, width, 3) uint8 RGB from a car pose. fov_deg is the horizontal FOV."""

    def __init__(
        self,
        client: int,
        width: int,
        height: int,
        fov_deg: float,
        lighting: str,
        glare_target: tuple[float, float, float],
        car: CarSpec = CAR,
    ) -> None:
        if not (16 <= width <= 2048 and 16 <= height <= 2048):
            raise ValueError(f"image size must be 16..2048 per side, got {width}x{height}")
        if not 20.0 <= fov_deg <= 160.0:
            raise ValueError(f"fov_deg must be in [20, 160], got {fov_deg}")
        self.client, self.width, self.height, self.car = client, width, height, car
        self.light = LIGHTING[lighting]
        self.glare_target = glare_target
        half_h = math.atan(math.tan(math.radians(fov_deg) / 2) * height / width)
        self._proj = p.computeProjectionMatrixFOV(
            math.degrees(2 * half_h), width / height, _NEAR_M, _FAR_M
        )
        self._proj_np = np.array(self._proj, np.float64).reshape(4, 4).T
        self._cols = np.arange(width, dtype=np.float32)
        self._rows = np.arange(height, dtype=np.float32)

    def render(self, pose: tuple[float, float, float]) -> np.ndarray:
        x_m, y_m, yaw = pose
        c, s = math.cos(yaw), math.sin(yaw)
        eye = (
            x_m + c * self.car.camera_forward_m,
            y_m + s * self.car.camera_forward_m,
            self.car.camera_height_m,
        )
        pitch = self.car.camera_pitch_rad
        target = (
            eye[0] + c * math.cos(pitch),
            eye[1] + s * math.cos(pitch),
            eye[2] + math.sin(pitch),
        )
        view = p.computeViewMatrix(eye, target, (0.0, 0.0, 1.0))
        light = self.light
        _, _, rgba, depth, _ = p.getCameraImage(
            self.width,
            self.height,
            view,
            self._proj,
            lightDirection=light.light_direction,
            lightAmbientCoeff=light.ambient,
            lightDiffuseCoeff=light.diffuse,
            lightSpecularCoeff=light.specular,
            shadow=0,
            renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK,
            physicsClientId=self.client,
        )
        rgba = np.asarray(rgba, np.uint8).reshape(self.height, self.width, 4)
        image = np.ascontiguousarray(rgba[:, :, :3])
        image[np.asarray(depth).reshape(self.height, self.width) > _SKY_DEPTH] = _CEILING_RGB
        if light.gain != 1.0:
            image = (image.astype(np.float32) * light.gain).astype(np.uint8)
        if light.glare > 0.0:
            image = self._glare(image, view)
        return image

    def _glare(self, image: np.ndarray, view: tuple[float, ...]) -> np.ndarray:
        """Blend towards white around the window's projection and down its floor reflection."""
        point = np.array([*self.glare_target, 1.0])
        clip = self._proj_np @ (np.array(view, np.float64).reshape(4, 4).T @ point)
        haze = 0.12 * self.light.glare
        if clip[3] <= 0.0:  # the window is behind the camera: only a little haze
            out = image.astype(np.float32) * (1 - haze) + 255 * haze
            return out.astype(np.uint8)
        u = (clip[0] / clip[3] + 1) / 2 * self.width
        v = (1 - clip[1] / clip[3]) / 2 * self.height
        sx = 0.14 * self.width
        gx = np.exp(-((self._cols - u) ** 2) / (2 * sx**2))
        gy = np.exp(-((self._rows - v) ** 2) / (2 * (0.3 * self.height) ** 2))
        streak_x = np.exp(-((self._cols - u) ** 2) / (2 * (0.35 * sx) ** 2))
        below = np.clip((self._rows - v) / self.height * 2.0, 0.0, 1.0)
        streak_y = below * np.exp(-below * 1.2)
        mask = np.outer(gy, gx) + 0.9 * np.outer(streak_y, streak_x)
        alpha = np.clip(haze + self.light.glare * mask, 0.0, 0.92)[..., None]
        out = image.astype(np.float32) * (1 - alpha) + 255.0 * alpha
        return out.astype(np.uint8)
