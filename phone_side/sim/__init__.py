"""The hallway simulator: the paper's scenes in PyBullet, an expert driver, data collection.

Public API (imported lazily, so `import phone_side.sim` does not load PyBullet):

    load_scenario(name_or_path) -> Scenario     builtin_scenarios() -> list[str]
    HallwaySim(scenario, seed, width, height, fov_deg, control_hz, lighting)
    StepResult, Outcome, Expert(sim, plan), ScenarioError
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from phone_side.sim.expert import Expert
    from phone_side.sim.hallway_sim import HallwaySim, Outcome, StepResult
    from phone_side.sim.scenario import Scenario, ScenarioError, builtin_scenarios, load_scenario

__all__ = [
    "Expert",
    "HallwaySim",
    "Outcome",
    "Scenario",
    "ScenarioError",
    "StepResult",
    "builtin_scenarios",
    "load_scenario",
]

_HOME = {
    "Expert": "phone_side.sim.expert",
    "HallwaySim": "phone_side.sim.hallway_sim",
    "Outcome": "phone_side.sim.hallway_sim",
    "StepResult": "phone_side.sim.hallway_sim",
    "Scenario": "phone_side.sim.scenario",
    "ScenarioError": "phone_side.sim.scenario",
    "builtin_scenarios": "phone_side.sim.scenario",
    "load_scenario": "phone_side.sim.scenario",
}


def __getattr__(name: str) -> Any:
    if name in _HOME:
        return getattr(importlib.import_module(_HOME[name]), name)
    raise AttributeError(f"module 'phone_side.sim' has no attribute {name!r}")
