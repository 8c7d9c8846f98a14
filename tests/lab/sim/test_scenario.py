"""Scenario files: every built-in loads and validation errors name the file and the field."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from phone_side.lab.sim.scenario import ScenarioError, builtin_scenarios, load_scenario

EXPECTED = {"S010", "S110", "S011", "empty", "zigzag", "moving-car", "moving-ped", "moving-car-ped"}


def test_the_paper_scenarios_are_built_in() -> None:
    assert set(builtin_scenarios()) >= EXPECTED


@pytest.mark.parametrize("name", builtin_scenarios())
def test_every_builtin_loads(name: str) -> None:
    scenario = load_scenario(name)
    assert scenario.name == name
    assert scenario.start.x_m < scenario.goal_x_m <= scenario.hallway.length_m
    assert scenario.description


def test_zigzag_widens_after_the_first_group() -> None:
    hallway = load_scenario("zigzag").hallway
    assert hallway.section_at(8.0).width_m > hallway.section_at(3.0).width_m
    assert {"cone_large", "cone_small", "bin"} <= {
        o.kind for o in load_scenario("zigzag").obstacles
    }
    assert hallway.doors


def test_a_path_loads_too(tmp_path: Path) -> None:
    path = _write(tmp_path, _minimal())
    scenario = load_scenario(path)
    assert scenario.name == "scene" and scenario.lighting == "normal"
    assert scenario.obstacles[0].name == "cone_large#0"


def _minimal() -> dict[str, Any]:
    return {
        "hallway": {"length_m": 6.0, "sections": [{"x_start_m": 0.0, "width_m": 2.4}]},
        "goal_x_m": 5.0,
        "obstacles": [{"type": "cone_large", "x_m": 2.5, "y_m": 0.0}],
    }


def _write(tmp_path: Path, data: Any) -> Path:
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize(
    ("change", "field", "words"),
    [
        (lambda d: d.pop("goal_x_m"), "goal_x_m", "missing"),
        (lambda d: d["obstacles"][0].update(type="conee"), "obstacles[0].type", "unknown type"),
        (lambda d: d["obstacles"][0].update(y_m=5.0), "obstacles[0].y_m", "must be in"),
        (lambda d: d["obstacles"][0].update(colour=[1, 0, 0]), "obstacles[0].colour", "unknown"),
        (lambda d: d["obstacles"][0].update(color=[1, 0]), "obstacles[0].color", "3..3 items"),
        (
            lambda d: d["hallway"]["sections"][0].update(width_m="2"),
            "hallway.sections[0].width_m",
            "must be a number",
        ),
        (lambda d: d.update(lighting="disco"), "lighting", "must be one of"),
        (lambda d: d.update(goal_x_m=9.0), "goal_x_m", "must be in"),
        (
            lambda d: d["obstacles"][0].update(
                motion={"waypoints": [[3, 0]], "speed_mps": 0.3, "mode": "zigzag"}
            ),
            "obstacles[0].motion.mode",
            "must be one of",
        ),
    ],
)
def test_validation_errors_name_file_and_field(
    tmp_path: Path, change: Any, field: str, words: str
) -> None:
    data = _minimal()
    change(data)
    with pytest.raises(ScenarioError) as err:
        load_scenario(_write(tmp_path, data))
    message = str(err.value)
    assert message.startswith(f"{tmp_path / 'scene.json'}: {field}: "), message
    assert words in message and "\n" not in message


def test_bad_json_and_unknown_names_are_clear(tmp_path: Path) -> None:
    path = tmp_path / "broken.json"
    path.write_text("{not json")
    with pytest.raises(ScenarioError, match=r"broken\.json: not valid JSON"):
        load_scenario(path)
    with pytest.raises(ScenarioError, match=r"no such scenario.*built-ins: .*S010"):
        load_scenario("S999")
    assert issubclass(ScenarioError, ValueError)
