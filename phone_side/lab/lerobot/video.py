"""The camera as LeRobot stores it, through PyAV: AV1 mp4 files that episodes follow each other
in, frame i at i / fps. Written with LeRobot's default RGB encoder settings, probed for the
feature's `info`, read back in order for an import.
"""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path
from typing import Any, Final

import av
import numpy as np

from phone_side.lab.lerobot.layout import LeRobotFormatError

# LeRobot's default RGB encoder (lerobot/configs/video.py): AV1 by SVT, yuv420p, a keyframe
# every 2 frames so random access decodes little, CRF 30, preset 12.
VIDEO_CODEC: Final = "libsvtav1"
PIX_FMT = "yuv420p"
GOP = 2
CRF = 30
PRESET = 12
FAST_DECODE = 0
TIME_TOLERANCE_S = 1e-4  # LeRobotDataset's default tolerance_s between a query and a frame


class VideoFile:
    """One mp4 of AV1 frames appended at 1/fps steps; `bytes` counts what the encoder gave."""

    def __init__(self, path: Path, fps: int, height: int, width: int) -> None:
        os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its banner unless told not to
        self._container = av.open(str(path), "w")
        options = {
            "g": str(GOP),
            "crf": str(CRF),
            "preset": str(PRESET),
            "svtav1-params": f"fast-decode={FAST_DECODE}",
        }
        self._stream = self._container.add_stream(VIDEO_CODEC, rate=fps, options=options)
        self._stream.width, self._stream.height = width, height
        self._stream.pix_fmt = PIX_FMT
        self._stream.time_base = Fraction(1, fps)
        self.frames = 0
        self.bytes = 0

    def add(self, image_rgb: np.ndarray) -> None:
        frame = av.VideoFrame.from_ndarray(image_rgb, format="rgb24")
        frame.pts = self.frames
        self._mux(self._stream.encode(frame))
        self.frames += 1

    def close(self) -> None:
        self._mux(self._stream.encode(None))
        self._container.close()

    def abandon(self) -> None:
        """Close without flushing the encoder: the file is about to be deleted."""
        self._container.close()

    def _mux(self, packets: list[av.Packet[Any]]) -> None:
        for packet in packets:
            self.bytes += packet.size
            self._container.mux(packet)


def probe_video(path: Path) -> dict[str, Any]:
    """The feature's `info` block as LeRobot writes it: the stream's own properties, then the
    encoder settings used."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        info: dict[str, Any] = {
            "video.height": stream.height,
            "video.width": stream.width,
            "video.codec": stream.codec.canonical_name,
            "video.pix_fmt": stream.pix_fmt,
            "video.fps": int(stream.base_rate or 0),
            "video.channels": 3,
            "has_audio": bool(container.streams.audio),
        }
    info.update(
        {
            "video.g": GOP,
            "video.crf": CRF,
            "video.preset": PRESET,
            "video.fast_decode": FAST_DECODE,
            "video.video_backend": "pyav",
            "video.extra_options": {},
            "is_depth_map": False,
        }
    )
    return info


class FrameCursor:
    """Walks one video file forward, handing out the frame shown at a given time (within
    LeRobot's tolerance), so a whole file is decoded once, in order."""

    def __init__(self, path: Path) -> None:
        if not path.is_file():
            raise LeRobotFormatError(f"missing {path}")
        self.path = path
        try:
            self._container = av.open(str(path))
            self._frames = self._container.decode(self._container.streams.video[0])
        except (av.FFmpegError, IndexError) as e:
            raise LeRobotFormatError(f"unreadable video {path}: {e}") from None
        self._current: av.VideoFrame | None = None
        self._next: av.VideoFrame | None = self._decode()

    def _decode(self) -> av.VideoFrame | None:
        try:
            return next(self._frames, None)
        except av.FFmpegError as e:
            raise LeRobotFormatError(f"unreadable video {self.path}: {e}") from None

    def at(self, t: float) -> np.ndarray:
        """RGB of the last frame at or before t + tolerance; it must lie within tolerance."""
        while self._next is not None and self._next.time <= t + TIME_TOLERANCE_S:
            self._current, self._next = self._next, self._decode()
        if self._current is None or abs(self._current.time - t) > TIME_TOLERANCE_S:
            raise LeRobotFormatError(f"{self.path}: no frame at {t:.4f} s")
        image: np.ndarray = self._current.to_ndarray(format="rgb24")
        return image

    def close(self) -> None:
        self._container.close()
