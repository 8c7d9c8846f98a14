"""The recipe's closed-loop check: how many of a fixed set of courses a policy drives to the goal.

The policy drives each course told at every frame the oracle's side for the next group (an
instant, always-right advisor, in this process: no link, no latency), one seeded start per
scene. Offline validation loss does not rank policies by how they drive, and the recipe's runs
spread widely (docs/policy.md), so the recipe ranks its models by this. The courses are drawn
from the generator's train split (its looks, not the held-out ones) at seeds the recipe never
trains on, and the evaluation suites never use the train split: choosing on them tunes nothing
that val or test report.
"""

from __future__ import annotations

import multiprocessing
from dataclasses import dataclass
from pathlib import Path

# Course families of the train split the check drives, `count` seeds each (0..count-1; the
# recipe trains on `single`-like scenes only). 40 courses: a course's outcome hardly depends on
# the start, so only more courses tell two good models apart (docs/policy.md, the check).
CHECK_SCENES = (
    ("one", 6), ("two", 8), ("three", 6), ("narrow", 6), ("wide", 6), ("dim", 4), ("backlight", 4),
)  # fmt: skip
CHECK_SEED = 7  # the start jitter's seed in every scene


@dataclass(frozen=True)
class CourseResult:
    scene: str
    outcome: str  # success | collision | timeout | off_course
    detail: str  # what was hit, or why it stopped


def write_check_scenes(
    folder: Path, scenes: tuple[tuple[str, int], ...] = CHECK_SCENES
) -> list[Path]:
    """The check's scenario files in `folder` (seeded: the same files every time)."""
    from phone_side.lab.sim.generate import write_scenes

    paths: list[Path] = []
    for family, count in scenes:
        paths += write_scenes(folder, family, "train", range(count))
    return paths


def check_policy(
    model: Path, scenes: list[Path], camera: str, control_hz: float, workers: int = 1
) -> list[CourseResult]:
    """Drive every scene once with `model`; results in the order of `scenes`."""
    job = _Drive(str(model), camera, control_hz)
    parts = [[str(s) for s in scenes[i::workers]] for i in range(max(1, workers))]
    if len(parts) == 1:
        done = [job(parts[0])]
    else:
        with multiprocessing.get_context("spawn").Pool(len(parts)) as pool:
            done = pool.map(job, parts)
    by_scene = {r.scene: r for part in done for r in part}
    return [by_scene[str(s)] for s in scenes]


@dataclass(frozen=True)
class _Drive:
    """Drives a list of scenes in one process (picklable, for spawned workers)."""

    model: str
    camera: str
    control_hz: float

    def __call__(self, scenes: list[str]) -> list[CourseResult]:
        from phone_side.car.policy.load import load_policy
        from phone_side.lab.sim.hallway_sim import HallwaySim

        policy = load_policy(self.model, threads=1)
        results = []
        for scene in scenes:
            with HallwaySim(scene, control_hz=self.control_hz, camera=self.camera) as sim:
                image = sim.reset(CHECK_SEED)
                while True:
                    out = policy.act(image, sim.oracle_command())
                    step = sim.step(out.steering, out.throttle)
                    if step.done:
                        break
                    image = step.image
            assert step.outcome is not None
            results.append(CourseResult(scene, step.outcome.kind, step.outcome.detail))
        return results
