"""The weight-free baseline: OpenCV free-space analysis (`advisor_server.freespace`).

The embedded default: no model, no GPU, about 4 ms a frame, and a fallback when the
model is down. Runs on worker threads (OpenCV releases the GIL). The floor is measured with
the camera geometry the frame carries (field of view, height, pitch); a frame without one is
taken to come from the simulator's own camera (freespace.Params' defaults). A LEFT or RIGHT
says how far it holds (`valid_for_m`: until the car is past the group it is about, measured
on the floor), so the car keeps a late answer through that group and not past it; where the
next blocking group is in sight too, the answer names it (`then_command`, up to
`then_valid_for_m`), and the car drives on it past the first as far as its answers agree.
The camera's pitch is calibrated per car over its frames (`advisor_server.calibration`): the
pitch a car says its mount has is rarely the one it has.
"""

from __future__ import annotations

import dataclasses

from advisor_server.backends.base import Advice, AdviceRequest, WorkerThreads
from advisor_server.calibration import PitchCalibration
from advisor_server.freespace import Params, analyse


class VisionBackend:
    name = "vision"
    model = "freespace-v1"

    def __init__(self, workers: int = 2, params: Params | None = None) -> None:
        self._threads = WorkerThreads(workers, "vision")
        self._params = params or Params()
        self._pitch = PitchCalibration()

    async def start(self) -> None:
        return None

    async def advise(self, request: AdviceRequest) -> Advice:
        params = params_for(self._params, request.camera)
        camera = (request.vehicle, tuple(sorted((request.camera or {}).items())))
        pitch_down_deg = self._pitch.pitch_down_deg(camera)
        result = await self._threads.run(lambda: analyse(request.rgb, params, pitch_down_deg))
        self._pitch.add(camera, result.horizon_pitch_deg)  # on the event loop: no lock needed
        return Advice(
            result.command, result.explain(), result.reason, result.confidence,
            valid_for_m=result.holds_for_m, then_command=result.then_command,
            then_valid_for_m=result.then_holds_for_m,
        )  # fmt: skip

    async def ready(self) -> bool:
        return True

    async def close(self) -> None:
        self._threads.close()


def params_for(base: Params, camera: dict[str, float] | None) -> Params:
    """`base` with the frame's camera geometry (wire Frame.camera) where it has one."""
    if camera is None:
        return base
    return dataclasses.replace(
        base,
        fov_deg=camera["hfov_deg"],
        camera_height_m=camera["height_m"],
        camera_pitch_down_deg=-camera["pitch_deg"],
    )
