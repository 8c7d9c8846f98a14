"""The car's advisor link for evaluation: the real zenoh wire, but advice delivered in
simulation time through a LatencyGate, and frames published before `offer_frame` returns so a
trial does not depend on how fast a worker thread happens to run."""

from __future__ import annotations

import logging

import zenoh

from phone_side.car.advisor_link import FrameJob, frame_message
from phone_side.lab.evaluation.latency import LatencyGate
from shared import (
    Clock,
    Command,
    Instruction,
    Keys,
    ProtocolError,
    Telemetry,
    decode_as,
    encode,
    has_subscribers,
    undeclare,
)

log = logging.getLogger(__name__)


class EvalLink:
    """Implements the control loop's Link protocol over `session` for one vehicle."""

    def __init__(
        self,
        session: zenoh.Session,
        vehicle: str,
        gate: LatencyGate,
        clock: Clock,
        *,
        keys: Keys | None = None,
        jpeg_quality: int = 80,
    ) -> None:
        keys = keys or Keys()
        self.vehicle = vehicle
        self.gate = gate
        self.clock = clock
        self.jpeg_quality = jpeg_quality
        self.malformed = 0
        self._frames = session.declare_publisher(keys.frame(vehicle))
        # A callback, not a ring channel: the gate may be waiting for exactly this answer.
        self._instructions = session.declare_subscriber(keys.instruction(vehicle), self._arrived)

    @property
    def matched(self) -> bool:
        """An advisor subscribes to this vehicle's frames."""
        return has_subscribers(self._frames)

    def offer_frame(self, job: FrameJob) -> bool:
        frame = frame_message(self.vehicle, job, self.jpeg_quality)
        self.gate.sent(job.seq, job.t_capture_ns)
        self._frames.put(encode(frame))
        return True

    def offer_telemetry(self, telemetry: Telemetry) -> None:
        """Telemetry is not evaluated; the trial reads the loop's reports directly."""

    def poll_instructions(self) -> list[bytes]:
        return [encode(answer) for answer in self.gate.release(self.clock.now_ns())]

    def poll_controls(self) -> list[bytes]:
        return []

    def close(self) -> None:
        undeclare(self._instructions, self._frames)

    def _arrived(self, sample: zenoh.Sample) -> None:
        try:
            self.gate.arrived(decode_as(sample.payload.to_bytes(), Instruction))
        except ProtocolError as err:
            self.malformed += 1
            log.debug("instruction dropped: %s", err)


class FixedAdvice:
    """An in-process advisor that answers every frame at once with one `command`: it drives
    the training scenes with a chosen instruction, so each row of the policy's V is checked."""

    def __init__(self, vehicle: str, command: Command) -> None:
        self.vehicle = vehicle
        self.command = command
        self._answers: list[bytes] = []

    def offer_frame(self, job: FrameJob) -> bool:
        answer = Instruction(
            vehicle=self.vehicle, frame_seq=job.seq, t_capture_ns=job.t_capture_ns,
            command=self.command, confidence=1.0, backend="fixed", model="none",
            server="in-process", t_server_recv_ns=0, t_server_done_ns=0,
        )  # fmt: skip
        self._answers.append(encode(answer))
        return True

    def offer_telemetry(self, telemetry: Telemetry) -> None:
        """Telemetry is not evaluated."""

    def poll_instructions(self) -> list[bytes]:
        answers, self._answers = self._answers, []
        return answers

    def poll_controls(self) -> list[bytes]:
        return []

    def close(self) -> None:
        self._answers.clear()
