"""The recorder: writes driving data as dataset routes, off the control loop's thread.

A tick hook of the control loop: each new frame, with the action applied to it, goes to a
worker thread that writes it through `phone_side.car.dataset.RouteWriter` (JPEG + one CSV row,
rows flushed at least once a second). The hand-off queue is short and drops (and counts)
frames when the disk falls behind, so the loop never waits on the disk and a crash loses at
most about the last second.
A route is started and stopped by the operator (teleop) or once per episode.
"""

from __future__ import annotations

import itertools
import logging
import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from phone_side.car.cameras import CameraFrame
from phone_side.car.control_loop import TickReport
from phone_side.car.dataset import RouteWriter
from shared import Command

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class _Start:
    route_id: str
    label: Command


@dataclass(frozen=True, slots=True)
class _Sample:
    image_rgb: np.ndarray
    t_ns: int
    steering: float
    throttle: float


class _Stop:
    pass


class _Close:
    pass


_Item = _Start | _Sample | _Stop | _Close


class Recorder:
    """Records routes under `root`; `start_route` / `stop_route` bracket one route."""

    def __init__(
        self,
        root: str | Path,
        *,
        camera_profile: str,
        source: str = "car",
        queue_frames: int = 15,
        jpeg_quality: int = 90,
    ) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.camera_profile = camera_profile
        self.source = source
        self.jpeg_quality = jpeg_quality
        self._queue: queue.Queue[_Item] = queue.Queue()
        self._queue_frames = queue_frames
        self._recording = False
        self._numbers = itertools.count(1)
        self.frames_dropped = 0
        self.frames_written = 0
        self.routes_written: list[str] = []
        self._worker = threading.Thread(target=self._write_forever, name="recorder", daemon=True)
        self._worker.start()

    @property
    def recording(self) -> bool:
        return self._recording

    def start_route(self, label: Command) -> str:
        """Begin a route labelled `label` (ends the current one first); returns its id."""
        if self._recording:
            self.stop_route()
        stamp = time.strftime("%Y%m%d-%H%M%S")  # wall time, for the folder name only
        route_id = f"{stamp}-{label.value.lower()}-{next(self._numbers):03d}"
        self._queue.put(_Start(route_id, Command(label)))
        self._recording = True
        log.info("recording route %s (%s)", route_id, label.value)
        return route_id

    def stop_route(self) -> None:
        if self._recording:
            self._recording = False
            self._queue.put(_Stop())

    def __call__(self, report: TickReport) -> None:
        """The tick hook: the tick's new frame, if any, with the action applied to it."""
        if report.frame is not None:
            self.offer(report.frame, report.decision.steering, report.decision.throttle)

    def offer(self, frame: CameraFrame, steering: float, throttle: float) -> None:
        """Queue one frame of the current route; never blocks (drops when the disk lags)."""
        if not self._recording:
            return
        if self._queue.qsize() >= self._queue_frames:
            self.frames_dropped += 1
            return
        self._queue.put(_Sample(frame.image_rgb, frame.t_capture_ns, steering, throttle))

    def close(self) -> None:
        """Finish the current route (marked complete) and stop the worker."""
        self.stop_route()
        self._queue.put(_Close())
        self._worker.join(timeout=10.0)

    def _write_forever(self) -> None:
        writer: RouteWriter | None = None
        while True:
            item = self._queue.get()
            if isinstance(item, _Start):
                if writer is not None:
                    self._finish(writer)
                writer = self._open(item)
            elif isinstance(item, _Sample):
                if writer is not None:
                    self._add(writer, item)
            elif writer is not None:  # _Stop or _Close
                self._finish(writer)
                writer = None
            if isinstance(item, _Close):
                return

    def _open(self, start: _Start) -> RouteWriter | None:
        writer = RouteWriter(
            self.root,
            start.route_id,
            label=start.label,
            source=self.source,
            camera_profile=self.camera_profile,
            jpeg_quality=self.jpeg_quality,
        )
        try:
            writer.open()
        except OSError as err:  # FileExistsError, a full or read-only disk
            log.error("cannot record route %s: %s", start.route_id, err)
            return None
        return writer

    def _add(self, writer: RouteWriter, sample: _Sample) -> None:
        try:
            writer.add(sample.image_rgb, sample.t_ns, sample.steering, sample.throttle)
        except ValueError as err:  # a frame the format refuses (e.g. a repeated timestamp)
            self.frames_dropped += 1
            log.debug("frame not recorded: %s", err)
            return
        self.frames_written += 1

    def _finish(self, writer: RouteWriter) -> None:
        writer.close(complete=True)
        self.routes_written.append(writer.route_id)
        log.info("route %s done: %d frames", writer.route_id, writer.frames)
