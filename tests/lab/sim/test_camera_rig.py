"""Camera rigs, new obstacle kinds and scene looks: the phone frame the car's crop expects."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from phone_side.car.camera_profiles import get_profile
from phone_side.lab.sim.camera import Camera
from phone_side.lab.sim.generate import generate
from phone_side.lab.sim.hallway_sim import HallwaySim
from phone_side.lab.sim.scenario import KINDS, ScenarioError, load_scenario, parse_scenario


def test_the_iphone_rig_draws_the_crop_window_as_a_full_render_would() -> None:
    with HallwaySim("zigzag", camera="iphone") as sim:
        image = sim.reset(0)
        assert image.shape == (480, 640, 3)
        full = Camera(sim._client, 640, 480, 101.0, "normal", (13.5, 0.0, 1.1), sim.car)
        reference = full.render(sim.pose)
    rows, cols = slice(140, 330), slice(130, 510)
    differ = np.any(image[rows, cols] != reference[rows, cols], axis=2)
    assert differ.mean() < 1e-4  # the same pixels, but for a few on a triangle's edge
    assert get_profile("iphone").apply(image).shape == (160, 320, 3)


def test_a_windowed_rig_refuses_another_size() -> None:
    with pytest.raises(ValueError, match="iphone rig has its own"):
        HallwaySim("S010", width=320, camera="iphone")
    with pytest.raises(ValueError, match="unknown camera rig"):
        HallwaySim("S010", camera="gopro")


def _scene(**changes: object) -> dict[str, Any]:
    doc = generate("one", "test", 0, check=False)
    doc.update(changes)
    return doc


def test_scene_camera_mount_and_sensor_change_the_image_and_repeat_per_seed() -> None:
    plain = parse_scenario(_scene(camera={}, lighting="normal"), source="a", default_name="a")
    noisy = parse_scenario(
        _scene(camera={"height_m": 0.24, "pitch_deg": -10, "noise": 5, "jpeg_quality": 50},
               lighting="normal"),
        source="b", default_name="b",
    )  # fmt: skip
    with HallwaySim(plain) as a, HallwaySim(noisy) as b:
        first, second = a.reset(0), b.reset(0)
        assert np.abs(first.astype(int) - second).mean() > 5
        assert np.array_equal(b.reset(0), second)  # the same seed, the same noise
        assert not np.array_equal(b.reset(1), second)


def test_every_kind_renders_and_is_hit() -> None:
    obstacles = [{"type": kind, "x_m": 1.5 + 1.0 * i, "y_m": 0.0} for i, kind in enumerate(KINDS)]
    doc = {
        "hallway": {"length_m": 16.0, "sections": [{"x_start_m": 0.0, "width_m": 3.0}],
                    "floor_pattern": "checker", "wall_color": [0.5, 0.6, 0.7]},
        "goal_x_m": 15.0, "lighting": "coloured", "obstacles": obstacles,
    }  # fmt: skip
    scenario = parse_scenario(doc, source="kinds", default_name="kinds")
    with HallwaySim(scenario, width=64, height=32) as sim:
        sim.reset(0)
        for i, kind in enumerate(KINDS):
            assert sim._world.first_contact((1.5 + 1.0 * i, 0.0, 0.0)) == f"{kind}#{i}"


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"camera": {"jpeg_quality": 3}}, "camera.jpeg_quality"),
        ({"camera": {"zoom": 2}}, "camera.zoom: unknown field"),
        ({"lighting": "neon"}, "lighting: must be one of"),
    ],
)
def test_bad_scene_fields_name_the_field(change: dict[str, Any], message: str) -> None:
    doc = {**load_scenario_doc("S010"), **change}
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(doc, source="s.json", default_name="s")


def test_bad_hallway_look_and_ball_height() -> None:
    doc = load_scenario_doc("S010")
    doc["hallway"]["floor_pattern"] = "carpet"
    with pytest.raises(ScenarioError, match=r"hallway\.floor_pattern"):
        parse_scenario(doc, source="s.json", default_name="s")
    doc = load_scenario_doc("S010")
    doc["obstacles"] = [{"type": "ball", "x_m": 2.0, "y_m": 0.0, "height_m": 1.0}]
    with pytest.raises(ScenarioError, match="as high as it is wide"):
        parse_scenario(doc, source="s.json", default_name="s")


def load_scenario_doc(name: str) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads(Path(load_scenario(name).source).read_text())
    return doc
