"""What the server knows about each vehicle, for /v1/status and the dashboard. Loop-only.

Holds the latest frame the advisor looked at, the latest instruction and a short latency
history; `version` grows on every change so the dashboard's stream sends only what changed.
"""

from __future__ import annotations

import collections
import dataclasses
from typing import Any

from shared import Frame, Instruction

LATENCY_HISTORY = 60


@dataclasses.dataclass(slots=True)
class VehicleView:
    vehicle: str
    frame_jpeg: bytes | None = None
    frame_seq: int | None = None
    instruction: Instruction | None = None
    t_instruction_ns: int = 0  # server clock, when it was published
    latencies_ms: collections.deque[tuple[int, float, float]] = dataclasses.field(
        default_factory=lambda: collections.deque(maxlen=LATENCY_HISTORY)
    )  # (frame seq, receive->done, model)
    version: int = 0


class Vehicles:
    def __init__(self) -> None:
        self._views: dict[str, VehicleView] = {}
        self.version = 0

    def _bump(self, view: VehicleView) -> None:
        self.version += 1
        view.version = self.version

    def frame_seen(self, frame: Frame) -> None:
        """The frame a job is about to judge (what the dashboard shows)."""
        view = self._views.setdefault(frame.vehicle, VehicleView(frame.vehicle))
        view.frame_jpeg = frame.image
        view.frame_seq = frame.seq
        self._bump(view)

    def answered(self, instruction: Instruction, model_ms: float) -> None:
        view = self._views.setdefault(instruction.vehicle, VehicleView(instruction.vehicle))
        view.instruction = instruction
        view.t_instruction_ns = instruction.t_server_done_ns
        total_ms = (instruction.t_server_done_ns - instruction.t_server_recv_ns) / 1e6
        view.latencies_ms.append((instruction.frame_seq, total_ms, model_ms))
        self._bump(view)

    def frame_jpeg(self, vehicle: str) -> bytes | None:
        view = self._views.get(vehicle)
        return None if view is None else view.frame_jpeg

    def forget(self, vehicles: list[str]) -> None:
        for vehicle in vehicles:
            self._views.pop(vehicle, None)

    def describe(self, now_ns: int, since_version: int = 0) -> list[dict[str, Any]]:
        """JSON-ready views changed after `since_version` (0: all)."""
        return [
            _describe(view, now_ns)
            for view in sorted(self._views.values(), key=lambda v: v.vehicle)
            if view.version > since_version
        ]


def _describe(view: VehicleView, now_ns: int) -> dict[str, Any]:
    instruction = None
    if view.instruction is not None:
        instruction = view.instruction.to_map()
        instruction["age_s"] = round((now_ns - view.t_instruction_ns) / 1e9, 3)
    return {
        "vehicle": view.vehicle,
        "frame_seq": view.frame_seq,
        "instruction": instruction,
        "latency_ms": [
            {"seq": seq, "total": round(total, 2), "model": round(model, 2)}
            for seq, total, model in view.latencies_ms
        ],
        "version": view.version,
    }
