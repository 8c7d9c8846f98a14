"""Small fakes the car tests share: a policy, a camera, an actuator, an in-process link, and a
simulator that ends each episode after a few steps."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np

from phone_side.car.advisor_link import FrameJob
from phone_side.car.cameras import CameraFrame
from shared import Clock, Command, Instruction, Telemetry, encode

VEHICLE = "car-1"


def instruction_for(
    seq: int,
    t_capture_ns: int,
    command: Command | None = Command.LEFT,
    vehicle: str = VEHICLE,
    valid_for_m: float | None = None,
) -> Instruction:
    return Instruction(
        vehicle=vehicle,
        frame_seq=seq,
        t_capture_ns=t_capture_ns,
        command=command,
        valid_for_m=valid_for_m,
        backend="test",
        model="test",
        server="test-server",
        t_server_recv_ns=0,
        t_server_done_ns=1,
    )


@dataclass(frozen=True)
class FakeAction:
    steering: float
    throttle: float
    command: Command
    probs: tuple[float, float, float] | None = None  # a class head, where the fake has one
    values: tuple[tuple[float, float], ...] | None = None  # V's rows, with the class head


class FakePolicy:
    """Steers by the instruction's row (LEFT -steer, MIDDLE 0, RIGHT +steer) at a fixed
    throttle; its own choice is always MIDDLE; records every instruction it was given.
    `probs`: what its class head says (LEFT, MIDDLE, RIGHT); None: it has none."""

    def __init__(
        self,
        steer: float = 0.5,
        throttle: float = 0.8,
        probs: tuple[float, float, float] | None = None,
    ) -> None:
        self.steering = {Command.LEFT: -steer, Command.MIDDLE: 0.0, Command.RIGHT: steer}
        self.throttle = throttle
        self.probs = probs
        self.calls: list[Command | None] = []

    def act(self, image_rgb: np.ndarray, instruction: Command | None) -> FakeAction:
        self.calls.append(instruction)
        command = instruction or Command.MIDDLE
        values = None
        if self.probs is not None:
            values = tuple((self.steering[c], self.throttle) for c in Command)
        return FakeAction(self.steering[command], self.throttle, command, self.probs, values)


class FakeCamera:
    """A camera that captures a fresh frame whenever `capture()` is called."""

    def __init__(self, clock: Clock, shape: tuple[int, int] = (48, 64)) -> None:
        self.clock = clock
        self.shape = shape
        self._latest: CameraFrame | None = None
        self._index = 0

    def capture(self) -> CameraFrame:
        image = np.full((*self.shape, 3), self._index % 256, dtype=np.uint8)
        self._latest = CameraFrame(image, self.clock.now_ns(), self._index)
        self._index += 1
        return self._latest

    def latest(self) -> CameraFrame | None:
        return self._latest

    def close(self) -> None:
        pass


class RecordingActuator:
    def __init__(self) -> None:
        self.applied: list[tuple[float, float]] = []
        self.halts: list[float] = []  # monotonic time of each halt()

    def apply(self, steering: float, throttle: float) -> None:
        self.applied.append((steering, throttle))

    def halt(self) -> None:
        self.halts.append(time.monotonic())

    def close(self) -> None:
        pass


@dataclass
class FakeLink:
    """An in-process advisor link; tests answer frames by pushing payloads."""

    busy: bool = False
    frames: list[FrameJob] = field(default_factory=list)
    telemetry: list[Telemetry] = field(default_factory=list)
    instructions: list[bytes] = field(default_factory=list)
    controls: list[bytes] = field(default_factory=list)

    def offer_frame(self, job: FrameJob) -> bool:
        if self.busy:
            return False
        self.frames.append(job)
        return True

    def offer_telemetry(self, telemetry: Telemetry) -> None:
        self.telemetry.append(telemetry)

    def poll_instructions(self) -> list[bytes]:
        out, self.instructions = self.instructions, []
        return out

    def poll_controls(self) -> list[bytes]:
        out, self.controls = self.controls, []
        return out

    def answer(
        self,
        job: FrameJob,
        command: Command | None = Command.LEFT,
        valid_for_m: float | None = None,
    ) -> None:
        instruction = instruction_for(job.seq, job.t_capture_ns, command, valid_for_m=valid_for_m)
        self.instructions.append(encode(instruction))


@dataclass
class FakeOutcome:
    kind: str
    detail: str
    t_s: float


@dataclass
class FakeStep:
    image: np.ndarray
    t_s: float
    done: bool
    outcome: FakeOutcome | None


class FakeSim:
    """Ends the episode after `steps_to_goal` steps."""

    def __init__(self, steps_to_goal: int = 5) -> None:
        self.steps_to_goal = steps_to_goal
        self.steps = 0
        self.applied: list[tuple[float, float]] = []
        self.seeds: list[int | None] = []

    def reset(self, seed: int | None = None) -> np.ndarray:
        self.steps = 0
        self.seeds.append(seed)
        return np.zeros((160, 320, 3), np.uint8)

    def step(self, steering: float, throttle: float) -> FakeStep:
        self.steps += 1
        self.applied.append((steering, throttle))
        done = self.steps >= self.steps_to_goal
        t_s = self.steps / 30
        outcome = FakeOutcome("success", "goal line reached", t_s) if done else None
        return FakeStep(np.full((160, 320, 3), self.steps, np.uint8), t_s, done, outcome)

    @property
    def pose(self) -> tuple[float, float, float]:
        """Straight down the hallway, 2 cm a step."""
        return (0.02 * self.steps, 0.0, 0.0)

    def frame_meta(self) -> dict[str, object]:
        return {"scenario": "fake", "x_m": 0.5, "steps": self.steps}

    def close(self) -> None:
        pass


class LiveCamera(FakeCamera):
    """A camera whose newest frame is always fresh: each `latest()` captures one."""

    def latest(self) -> CameraFrame | None:
        return self.capture()


class HangingPolicy(FakePolicy):
    """A FakePolicy whose `hang_at`-th call blocks until `release` is set (a stuck tick)."""

    def __init__(self, hang_at: int) -> None:
        super().__init__()
        self.hang_at = hang_at
        self.hanging = threading.Event()
        self.release = threading.Event()

    def act(self, image_rgb: np.ndarray, instruction: Command | None) -> FakeAction:
        if len(self.calls) + 1 == self.hang_at:
            self.hanging.set()
            self.release.wait(10.0)
        return super().act(image_rgb, instruction)
