"""The car's forward camera: TinyRenderer on the CPU, camera rigs and lighting presets.

A rig is the camera the simulator plays: the `sim` rig renders the policy's 320x160 input
directly; the `iphone` rig gives the paper's phone frame (640x480, 101 degrees) so that the
car's own camera profile crops it as it crops a real phone's. TinyRenderer's cost grows with
the pixels drawn, so the profile's crop window is rendered at full resolution through an
off-centre frustum (the same pixels a full render would have there) and the rest of the frame
at a quarter of it: the policy never looks outside the window.

Lighting is partly the renderer's own light model and partly a cheap, deterministic image
post-process (dimming, a colour cast; glare and haze around the bright end window), because
TinyRenderer has no bloom. "backlight" recreates the paper's failure case: strong light from
ahead and floor reflections. A scene's sensor noise and JPEG artefacts come last.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from phone_side.car.camera_profiles import PROFILES
from phone_side.lab.sim.bullet import p
from phone_side.lab.sim.car import CAR, CarSpec

_NEAR_M = 0.03
_FAR_M = 40.0
_NOISE_FRAMES = 8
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
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0)  # per-channel gain: coloured light


LIGHTING = {
    "normal": Lighting((-2.0, 1.0, 5.0), ambient=0.62, diffuse=0.45, specular=0.05),
    "dim": Lighting((-2.0, 1.0, 5.0), ambient=0.4, diffuse=0.3, specular=0.02, gain=0.45),
    "backlight": Lighting((6.0, 0.0, 1.5), ambient=0.45, diffuse=0.5, specular=0.9, glare=0.7),
    "coloured": Lighting(
        (2.0, -1.0, 5.0), ambient=0.55, diffuse=0.45, specular=0.05, tint=(1.0, 0.78, 0.55)
    ),
}


@dataclass(frozen=True)
class Rig:
    """A camera the simulator can play: its frame, its horizontal field of view, and the
    window (rows, cols) its car-side camera profile crops, drawn sharp; None: all of it."""

    name: str
    width: int
    height: int
    fov_deg: float
    window: tuple[tuple[int, int], tuple[int, int]] | None = None
    surround_scale: int = 4


def _profile_window(name: str) -> tuple[tuple[int, int], tuple[int, int]]:
    profile = PROFILES[name]
    assert profile.crop_rows is not None and profile.crop_cols is not None
    return profile.crop_rows, profile.crop_cols


RIGS = {
    "sim": Rig("sim", 320, 160, 90.0),
    "iphone": Rig("iphone", 640, 480, 101.0, window=_profile_window("iphone")),
}


def rig_for_profile(profile: str) -> str:
    """The rig that gives a camera profile's frames: its namesake, else the plain `sim` one."""
    return profile if profile in RIGS else "sim"


def get_rig(name: str) -> Rig:
    try:
        return RIGS[name]
    except KeyError:
        raise ValueError(f"unknown camera rig {name!r}; known: {', '.join(RIGS)}") from None


@dataclass(frozen=True)
class Sensor:
    """What the image sensor and its encoder add: Gaussian noise, then JPEG (0: off)."""

    noise: float = 0.0
    jpeg_quality: int = 0
    seed: int = 0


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
        window: tuple[tuple[int, int], tuple[int, int]] | None = None,
        surround_scale: int = 4,
        sensor: Sensor = Sensor(),
    ) -> None:
        if not (16 <= width <= 2048 and 16 <= height <= 2048):
            raise ValueError(f"image size must be 16..2048 per side, got {width}x{height}")
        if not 20.0 <= fov_deg <= 160.0:
            raise ValueError(f"fov_deg must be in [20, 160], got {fov_deg}")
        self.client, self.width, self.height, self.car = client, width, height, car
        self.light = LIGHTING[lighting]
        self.glare_target = glare_target
        self.window, self.sensor = window, sensor
        self._rng = np.random.default_rng(sensor.seed)
        # Sensor noise: a frame's worth drawn afresh cost a third of a phone frame's time, so
        # each frame takes one of a few fixed noise frames (int16, rounded), chosen at random.
        noise_rng = np.random.default_rng([sensor.seed, 1])
        frames = _NOISE_FRAMES if sensor.noise > 0.0 else 0
        self._noise = np.rint(
            noise_rng.standard_normal((frames, height, width, 3)) * sensor.noise
        ).astype(np.int16)
        half_w = _NEAR_M * math.tan(math.radians(fov_deg) / 2)
        half_h = half_w * height / width
        self._proj = _frustum_matrix(-half_w, half_w, -half_h, half_h)
        self._proj_np = np.array(self._proj, np.float64).reshape(4, 4).T
        self._surround_hw = (max(8, height // surround_scale), max(8, width // surround_scale))
        if window is not None:
            (r0, r1), (c0, c1) = window
            if not (0 <= r0 < r1 <= height and 0 <= c0 < c1 <= width):
                raise ValueError(f"window {window} is outside the {width}x{height} frame")
            left, right = (-half_w + 2 * half_w * col / width for col in (c0, c1))
            top, bottom = (half_h - 2 * half_h * row / height for row in (r0, r1))
            self._window_proj = _frustum_matrix(left, right, bottom, top)
        self._cols = np.arange(width, dtype=np.float32)
        self._rows = np.arange(height, dtype=np.float32)

    def reseed(self, seed: int) -> None:
        """Restart the sensor noise from `seed` (an episode's images repeat with its seed)."""
        self._rng = np.random.default_rng([self.sensor.seed, seed])

    def render(self, pose: tuple[float, float, float]) -> np.ndarray:
        view = self._view(pose)
        if self.window is None:
            image = self._draw(self.width, self.height, view, self._proj)
        else:
            (r0, r1), (c0, c1) = self.window
            small = self._draw(self._surround_hw[1], self._surround_hw[0], view, self._proj)
            image = cv2.resize(small, (self.width, self.height), interpolation=cv2.INTER_LINEAR)
            image[r0:r1, c0:c1] = self._draw(c1 - c0, r1 - r0, view, self._window_proj)
        light = self.light
        if light.gain != 1.0 or light.tint != (1.0, 1.0, 1.0):
            gain = np.array(light.tint, np.float32) * light.gain
            image = np.clip(image.astype(np.float32) * gain, 0, 255).astype(np.uint8)
        if light.glare > 0.0:
            image = self._glare(image, view)
        return self._sense(image)

    def segment(self, pose: tuple[float, float, float], height: int, width: int) -> np.ndarray:
        """(height, width) int body ids (-1: none) over what the policy sees (the profile's
        window, or the whole frame), sampled at cell centres; no light, noise or texture."""
        proj = self._proj if self.window is None else self._window_proj
        _, _, _, _, ids = p.getCameraImage(
            width,
            height,
            self._view(pose),
            proj,
            renderer=p.ER_TINY_RENDERER,
            physicsClientId=self.client,
        )
        return np.asarray(ids, np.int64).reshape(height, width)

    def _view(self, pose: tuple[float, float, float]) -> tuple[float, ...]:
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
        return tuple(p.computeViewMatrix(eye, target, (0.0, 0.0, 1.0)))

    def _draw(
        self, width: int, height: int, view: tuple[float, ...], proj: tuple[float, ...]
    ) -> np.ndarray:
        light = self.light
        _, _, rgba, depth, _ = p.getCameraImage(
            width,
            height,
            view,
            proj,
            lightDirection=light.light_direction,
            lightAmbientCoeff=light.ambient,
            lightDiffuseCoeff=light.diffuse,
            lightSpecularCoeff=light.specular,
            shadow=0,
            renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK,
            physicsClientId=self.client,
        )
        rgba = np.asarray(rgba, np.uint8).reshape(height, width, 4)
        image = np.ascontiguousarray(rgba[:, :, :3])
        image[np.asarray(depth).reshape(height, width) > _SKY_DEPTH] = _CEILING_RGB
        return image

    def _sense(self, image: np.ndarray) -> np.ndarray:
        if self.sensor.noise > 0.0:
            noise = self._noise[self._rng.integers(len(self._noise))]
            image = cv2.add(image, noise, dtype=cv2.CV_8U)  # saturating: 0..255
        if self.sensor.jpeg_quality:
            params = (cv2.IMWRITE_JPEG_QUALITY, self.sensor.jpeg_quality)
            ok, data = cv2.imencode(".jpg", image[:, :, ::-1], params)
            decoded = cv2.imdecode(data, cv2.IMREAD_COLOR) if ok else None
            if decoded is None:
                raise RuntimeError("OpenCV could not round-trip a frame through JPEG")
            image = np.ascontiguousarray(decoded[:, :, ::-1])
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
        glared: np.ndarray = out.astype(np.uint8)
        return glared


def _frustum_matrix(left: float, right: float, bottom: float, top: float) -> tuple[float, ...]:
    """OpenGL's glFrustum at the near plane, column-major as PyBullet takes it."""
    n, f = _NEAR_M, _FAR_M
    m = np.array(
        [
            [2 * n / (right - left), 0.0, (right + left) / (right - left), 0.0],
            [0.0, 2 * n / (top - bottom), (top + bottom) / (top - bottom), 0.0],
            [0.0, 0.0, -(f + n) / (f - n), -2 * f * n / (f - n)],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )
    return tuple(float(v) for v in m.T.reshape(-1))
