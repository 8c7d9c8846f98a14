"""Frames the oracle labels along an expert drive: what an advisor is judged against in
simulation (`bench/vision_agreement.py`, the vision backend's tests).

A frame falls in one of three categories: `decide` (the next blocking group's near edge is
0.3-3.0 m ahead, so LEFT or RIGHT matters), `middle` (no blocking group within the oracle's
look-ahead) and `other` (a group nearer than 0.3 m, being passed, or 3-4 m ahead); `other`
frames come only when asked for, so a score over all frames is one flag away.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from phone_side.lab.sim import oracle
from phone_side.lab.sim.expert import Expert
from phone_side.lab.sim.hallway_sim import HallwaySim
from phone_side.lab.sim.scenario import load_scenario
from shared import Command, decode_jpeg, encode_jpeg

DECIDE_M = (0.3, 3.0)


@dataclass(frozen=True)
class LabelledFrame:
    category: str  # decide | middle | other
    command: Command  # the oracle's
    rgb: np.ndarray  # (H, W, 3) uint8 as the rig renders it, after the wire's JPEG
    valid_for_m: float = 0.0  # how far the oracle's command holds from here (its answer's)
    then_command: Command | None = None  # the oracle's next decision, where it names one


def oracle_frames(
    scenario: str,
    seed: int,
    every: int,
    lighting: str | None = None,
    jpeg_quality: int = 85,
    camera: str = "sim",
    every_frame: bool = False,
) -> Iterator[LabelledFrame]:
    """Every `every`-th control step of the oracle expert's drive through `scenario` (a name or
    a path), seen by the `camera` rig; `other` frames too when every_frame."""
    with HallwaySim(load_scenario(scenario), seed=seed, lighting=lighting, camera=camera) as sim:
        sim.reset()
        expert = Expert(sim, "oracle")
        step = 0
        while True:
            steering, throttle, _ = expert.act()
            result = sim.step(steering, throttle)
            step += 1
            if result.done:
                return
            if step % every:
                continue
            x_m = sim.pose[0]
            group = oracle.next_group(sim.groups, x_m, sim.car)
            if group is None:
                category = "middle"
            elif DECIDE_M[0] <= group.x_min_m - (x_m + sim.car.half_length_m) <= DECIDE_M[1]:
                category = "decide"
            elif every_frame:
                category = "other"
            else:
                continue
            rgb = decode_jpeg(encode_jpeg(result.image, jpeg_quality))
            meta = sim.frame_meta()
            then = meta.get("oracle_then")
            yield LabelledFrame(
                category, sim.oracle_command(), rgb, float(meta["oracle_valid_for_m"]),
                None if then is None else Command(then),
            )  # fmt: skip
