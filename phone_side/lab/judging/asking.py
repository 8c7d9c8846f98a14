"""Show recorded frames to a real advisor server, one at a time, and wait for each answer.

Frames go out through the car's own link (a `ZenohLink`: JPEG at the car's quality, the camera
geometry of the recording's profile), under a vehicle id of their own, so a server judged
here is the server a car talks to. One frame at a time: the wall time from sending a frame to
its answer is the advisor's latency, not a queue's.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from typing import Protocol

from phone_side.car.advisor_link import FrameJob
from phone_side.car.camera_profiles import get_profile
from phone_side.car.settings import DriveSettings
from phone_side.lab.judging.recordings import RecordedFrame
from phone_side.lab.judging.scoring import Verdict
from shared import CodriverError, Instruction, ProtocolError, decode_as, decode_jpeg

log = logging.getLogger(__name__)
POLL_S = 0.005


class AdvisorLink(Protocol):
    """What the asker needs of the car's link (ZenohLink)."""

    @property
    def advisor_present(self) -> bool: ...
    def offer_frame(self, job: FrameJob) -> bool: ...
    def poll_instructions(self) -> list[bytes]: ...


class Asker:
    """Asks one advisor, over `link`, about frames; `timeout_s` bounds each answer. `alive`
    says whether the advisor still runs (by default: whether it still subscribes), so one that
    died stops the judging at once instead of timing out on every frame left."""

    def __init__(
        self,
        link: AdvisorLink,
        *,
        timeout_s: float,
        alive: Callable[[], bool] | None = None,
        clock_s: Callable[[], float] = time.monotonic,
    ) -> None:
        self.link = link
        self.timeout_s = timeout_s
        self._alive = alive or (lambda: link.advisor_present)
        self._clock_s = clock_s
        self._seq = 0
        settings = DriveSettings()
        self._mount = (settings.camera_height_m, settings.camera_pitch_deg)

    def wait_for_advisor(self, timeout_s: float) -> bool:
        """True once a server subscribes to this vehicle's frames, False after `timeout_s`."""
        deadline = self._clock_s() + timeout_s
        while not self.link.advisor_present:
            if self._clock_s() > deadline:
                return False
            time.sleep(POLL_S)
        return True

    def ask_all(self, frames: list[RecordedFrame], camera_profile: str) -> Iterator[Verdict]:
        camera = get_profile(camera_profile).geometry(*self._mount)
        for frame in frames:
            yield self.ask(frame, camera)

    def ask(self, frame: RecordedFrame, camera: dict[str, float] | None) -> Verdict:
        """Send `frame` and wait for the answer to it; a timeout is a verdict without one."""
        self._seq += 1
        job = FrameJob(self._seq, time.monotonic_ns(), decode_jpeg(frame.jpeg), frame.meta, camera)
        sent_s = self._clock_s()
        deadline = sent_s + self.timeout_s
        while not self.link.offer_frame(job):  # the previous frame is still being sent
            if self._clock_s() > deadline:
                return Verdict(frame, None, None)
            time.sleep(POLL_S)
        while self._clock_s() <= deadline:
            if not self._alive():
                raise CodriverError(
                    f"the advisor went away at frame {frame.index} of {frame.recording}"
                )
            for payload in self.link.poll_instructions():
                try:
                    answer = decode_as(payload, Instruction)
                except ProtocolError as err:
                    log.warning("malformed answer ignored: %s", err)
                    continue
                if answer.frame_seq == job.seq:
                    latency_s = self._clock_s() - sent_s
                    return Verdict(frame, answer.command, latency_s, answer.reasoning)
            time.sleep(POLL_S)
        return Verdict(frame, None, None)
