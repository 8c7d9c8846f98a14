"""The car's zenoh link: frames and telemetry out, instructions and controls in.

Nothing here runs on the control loop's time: the loop hands a frame or a telemetry report to
a worker thread (one latest-value slot each; JPEG encoding and publishing happen there) and
polls ring channels that zenoh fills without calling any Python code. A ring channel keeps
the newest N samples and drops older ones, so a flood can never build a queue or stall zenoh.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh

from shared import (
    Frame,
    InvalidImage,
    Keys,
    ProtocolError,
    Telemetry,
    encode,
    encode_jpeg,
    has_subscribers,
    undeclare,
)

log = logging.getLogger(__name__)

INSTRUCTION_RING = 64  # per poll, at most this many instructions (a flood is cut to this)
CONTROL_RING = 8


@dataclass(frozen=True, slots=True)
class FrameJob:
    """A frame the loop wants sent; `(seq, t_capture_ns)` is already registered as sent."""

    seq: int
    t_capture_ns: int
    image_rgb: np.ndarray
    meta: dict[str, Any] | None = None
    camera: dict[str, float] | None = None  # the wire Frame's camera geometry


def frame_message(vehicle: str, job: FrameJob, jpeg_quality: int) -> Frame:
    """The wire Frame for `job`: its image as JPEG, its sequence and capture time."""
    height, width = job.image_rgb.shape[:2]
    return Frame(
        vehicle=vehicle,
        seq=job.seq,
        t_capture_ns=job.t_capture_ns,
        width=width,
        height=height,
        image=encode_jpeg(job.image_rgb, jpeg_quality),
        meta=job.meta,
        camera=job.camera,
    )


class ZenohLink:
    """Publishes on `<prefix>/<vehicle>/frame|telemetry`, polls `instruction` and `control`,
    and holds the liveliness token `<prefix>/@vehicle/<vehicle>` while open."""

    def __init__(
        self,
        session: zenoh.Session,
        vehicle: str,
        *,
        keys: Keys | None = None,
        jpeg_quality: int = 80,
        subscribe_instructions: bool = True,
    ) -> None:
        if not 1 <= jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in 1..100, got {jpeg_quality}")
        keys = keys or Keys()
        self._session = session
        self.vehicle = vehicle
        self.jpeg_quality = jpeg_quality
        drop = zenoh.CongestionControl.DROP  # a congested link loses a frame, never waits
        self._frame_pub = session.declare_publisher(keys.frame(vehicle), congestion_control=drop)
        self._telemetry_pub = session.declare_publisher(
            keys.telemetry(vehicle), congestion_control=drop
        )
        self._instructions = (
            session.declare_subscriber(
                keys.instruction(vehicle), zenoh.handlers.RingChannel(INSTRUCTION_RING)
            )
            if subscribe_instructions
            else None
        )
        self._controls = session.declare_subscriber(
            keys.control(vehicle), zenoh.handlers.RingChannel(CONTROL_RING)
        )
        self._token = session.liveliness().declare_token(keys.vehicle_token(vehicle))
        self._cond = threading.Condition()
        self._frame_job: FrameJob | None = None
        self._telemetry: Telemetry | None = None
        self._closing = False
        self.frames_published = 0
        self.frames_unmatched = 0
        self.telemetry_published = 0
        self.encode_failures = 0
        self.invalid_frames = 0
        self._worker = threading.Thread(target=self._publish_forever, name="link-tx", daemon=True)
        self._worker.start()

    @property
    def advisor_present(self) -> bool:
        """An advisor subscribes to this vehicle's frames right now."""
        return has_subscribers(self._frame_pub)

    @property
    def connected(self) -> bool:
        """The session holds a link to some peer or router right now."""
        info = self._session.info
        return bool(info.peers_zid() or info.routers_zid())

    def offer_frame(self, job: FrameJob) -> bool:
        """Queue a frame for encoding and publishing; False (nothing queued) while busy, or
        while no advisor subscribes (a frame nobody receives would only hold an in-flight
        slot until it timed out)."""
        if not self.advisor_present:
            self.frames_unmatched += 1
            return False
        with self._cond:
            if self._frame_job is not None:
                return False
            self._frame_job = job
            self._cond.notify()
            return True

    def offer_telemetry(self, telemetry: Telemetry) -> None:
        """Queue a report; an unsent older one is replaced (only the newest matters)."""
        with self._cond:
            self._telemetry = telemetry
            self._cond.notify()

    def poll_instructions(self) -> list[bytes]:
        return [] if self._instructions is None else _drain(self._instructions, INSTRUCTION_RING)

    def poll_controls(self) -> list[bytes]:
        return _drain(self._controls, CONTROL_RING)

    def close(self) -> None:
        """Stop the worker and undeclare everything; a second call does nothing."""
        with self._cond:
            if self._closing:
                return
            self._closing = True
            self._cond.notify()
        self._worker.join(timeout=5.0)
        undeclare(self._token, self._controls)
        if self._instructions is not None:
            undeclare(self._instructions)
        undeclare(self._telemetry_pub, self._frame_pub)

    def __enter__(self) -> ZenohLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _publish_forever(self) -> None:
        while True:
            with self._cond:
                while not self._closing and self._frame_job is None and self._telemetry is None:
                    self._cond.wait()
                if self._closing:
                    return
                telemetry, self._telemetry = self._telemetry, None
                job = self._frame_job  # cleared only once published: the slot says "busy"
            if telemetry is not None:
                self._telemetry_pub.put(encode(telemetry))
                self.telemetry_published += 1
            if job is not None:
                self._publish_frame(job)
                with self._cond:
                    self._frame_job = None

    def _publish_frame(self, job: FrameJob) -> None:
        try:
            frame = frame_message(self.vehicle, job, self.jpeg_quality)
        except InvalidImage as err:
            self.encode_failures += 1
            log.warning("frame %d not sent: %s", job.seq, err)
            return
        except ProtocolError as err:  # e.g. metadata the wire refuses: counted, logged once
            if self.invalid_frames == 0:
                log.error("frame %d not sent: %s", job.seq, err)
            self.invalid_frames += 1
            return
        self._frame_pub.put(encode(frame))
        self.frames_published += 1


def _drain(subscriber: Any, limit: int) -> list[bytes]:
    payloads: list[bytes] = []
    while len(payloads) < limit:
        sample = subscriber.try_recv()
        if sample is None:
            break
        payloads.append(sample.payload.to_bytes())
    return payloads
