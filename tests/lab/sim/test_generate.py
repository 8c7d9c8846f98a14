"""The scene generator: seeded, split-disjoint, appearance held out, every scene passable."""

from __future__ import annotations

import colorsys
import json
from pathlib import Path
from typing import Any

import pytest

from phone_side.cli import main
from phone_side.lab.sim import generate as gen
from phone_side.lab.sim.expert import expert_run
from phone_side.lab.sim.oracle import obstacle_groups
from phone_side.lab.sim.scenario import Scenario, load_scenario, parse_scenario
from shared import Command


def _hue(color: list[float]) -> float | None:
    h, s, _ = colorsys.rgb_to_hsv(*color)
    return None if s == 0 else h


def test_same_family_split_and_seed_give_the_same_scene() -> None:
    assert gen.generate("two", "test", 3) == gen.generate("two", "test", 3)
    assert gen.generate("two", "test", 3) != gen.generate("two", "test", 4)
    # the splits draw from their own streams: the same seed is another scene
    assert (
        gen.generate("two", "train", 3)["obstacles"] != gen.generate("two", "test", 3)["obstacles"]
    )


@pytest.mark.parametrize("split", ["train", "test"])
def test_test_split_holds_colours_and_kinds_train_never_has(split: str) -> None:
    held_out = split != "train"
    kinds, hues = set(), []
    for family in ("single", "one", "three"):
        for seed in range(3):
            for o in gen.generate(family, split, seed, check=False)["obstacles"]:
                kinds.add(o["type"])
                hues.append(_hue(o["color"]))
    allowed = gen._TEST_KINDS if held_out else gen._TRAIN_KINDS
    assert kinds <= set(allowed) and len(kinds) >= 3
    for hue in hues:
        if hue is None:  # greys: train only
            assert not held_out
            continue
        inside = any(lo <= hue < hi for lo, hi in gen._HELD_OUT_HUES)
        assert inside == held_out, hue
    if not held_out:  # kinds only the test split has never reach training
        assert not kinds & (set(gen._TEST_KINDS) - set(gen._TRAIN_KINDS))


def test_furniture_is_drawn_in_the_train_split_only() -> None:
    def kinds(split: str) -> set[str]:
        docs = [gen.generate("furnished", split, seed, check=False) for seed in range(4)]
        return {o["type"] for doc in docs for o in doc["obstacles"]}

    assert set(gen._FURNITURE) <= kinds("train")
    assert not set(gen._FURNITURE) & (kinds("val") | kinds("test"))
    # families without furniture never draw it, `cluttered` (which `furnished` builds on) included
    for family in ("single", "cluttered", "one"):
        docs = [gen.generate(family, "train", seed, check=False) for seed in range(4)]
        assert not set(gen._FURNITURE) & {o["type"] for doc in docs for o in doc["obstacles"]}


@pytest.mark.parametrize("family", sorted(gen.FAMILIES))
def test_every_family_gives_a_valid_clear_decision(family: str) -> None:
    doc = gen.generate(family, "val", 0)  # checked: the oracle's expert reaches the goal
    scenario = parse_scenario(doc, source="gen", default_name="gen")
    blocking = [g for g in obstacle_groups(scenario) if g.blocking]
    lo, hi = gen.FAMILIES[family].groups
    assert lo <= len(blocking) <= hi
    for g in blocking:
        left, right = (g.left.width_m if g.left else 0.0), (g.right.width_m if g.right else 0.0)
        if gen.FAMILIES[family].both_sides_free:
            assert min(left, right) >= gen.MIN_GAP_M
        else:
            assert abs(left - right) >= gen.MARGIN_M
    widths = [s.width_m for s in scenario.hallway.sections]
    assert all(1.6 <= w <= 4.0 for w in widths)


def test_mirror_swaps_the_decisions() -> None:
    two = parse_scenario(gen.generate("two", "test", 1), source="a", default_name="a")
    mirrored = parse_scenario(gen.generate("mirror", "test", 1), source="b", default_name="b")
    sides = [g.side for g in obstacle_groups(two) if g.blocking]
    mirrored_sides = [g.side for g in obstacle_groups(mirrored) if g.blocking]
    assert mirrored_sides == [s.mirrored() for s in sides]


@pytest.mark.parametrize(
    ("base", "twin"), [("single", "emptied"), ("cluttered", "cluttered-emptied")]
)
def test_emptied_is_the_scene_without_its_group(base: str, twin: str) -> None:
    assert gen.emptied_twin(base) == twin
    single, emptied = gen.generate(base, "train", 2), gen.generate(twin, "train", 2)
    assert emptied["name"] == f"train-{twin}-002"
    for key in ("hallway", "lighting", "camera", "start", "goal_x_m"):
        assert emptied[key] == single[key]
    kept = parse_scenario(emptied, source="e", default_name="e")
    assert not [g for g in obstacle_groups(kept) if g.blocking]
    assert all(o in single["obstacles"] for o in emptied["obstacles"])  # the wall things stay
    assert len(emptied["obstacles"]) < len(single["obstacles"])


def test_a_family_without_a_twin_is_a_clear_error() -> None:
    with pytest.raises(gen.GenerateError, match="'two' has no emptied twin"):
        gen.emptied_twin("two")


def _things_beside_the_group(doc: dict[str, Any]) -> tuple[Scenario, list[str], float]:
    """The scene, the things along the walls within 2.6 m of its one group, and how far off
    its section's centre line the group sits."""
    scenario = parse_scenario(doc, source="gen", default_name="gen")
    (group,) = [g for g in obstacle_groups(scenario) if g.blocking]
    members = {m.name for m in group.members}
    x_m = (group.x_min_m + group.x_max_m) / 2
    beside = [
        o.name for o in scenario.obstacles if o.name not in members and abs(o.x_m - x_m) < 2.6
    ]
    y_m = (min(m.y_min_m for m in group.members) + max(m.y_max_m for m in group.members)) / 2
    section = max(
        (s for s in scenario.hallway.sections if s.x_start_m <= x_m), key=lambda s: s.x_start_m
    )
    return scenario, beside, abs(y_m - section.center_y_m)


def _expert_passes(scenario: Scenario, side: Command) -> bool:
    _, outcome = expert_run(scenario, seed=0, plan=side)
    return outcome is not None and outcome.success


def test_cluttered_puts_things_beside_the_group_that_both_routes_pass() -> None:
    """`single` keeps every wall thing 2.6 m from the group, near the centre line; `cluttered`
    stands some beside it and moves the group off the centre line, and the expert still passes
    on either side (a route the expert cannot drive would teach nothing)."""
    singles = [_things_beside_the_group(gen.generate("single", "train", s)) for s in range(8)]
    assert not any(beside for _, beside, _ in singles)
    assert max(off for _, _, off in singles) <= 0.15 + 0.05  # a member's jitter: 0.05
    cluttered = [_things_beside_the_group(gen.generate("cluttered", "train", s)) for s in range(8)]
    assert max(off for _, _, off in cluttered) > 0.3
    crowded = [scenario for scenario, beside, _ in cluttered if beside]
    assert len(crowded) >= 2
    for scenario in crowded[:2]:
        assert _expert_passes(scenario, Command.LEFT) and _expert_passes(scenario, Command.RIGHT)


def test_cli_writes_scenario_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["sim", "generate", "--family", "one", "--split", "test", "--seeds", "2-3"]
    assert main([*args, "--out", str(tmp_path)]) == 0
    paths = sorted(tmp_path.glob("*.json"))
    assert [p.name for p in paths] == ["test-one-002.json", "test-one-003.json"]
    assert load_scenario(paths[0]).name == "test-one-002"
    assert json.loads(paths[1].read_text()) == gen.generate("one", "test", 3)
    assert main(["sim", "generate", "--family", "list"]) == 0
    assert "backlight" in capsys.readouterr().out
    assert main(["sim", "generate", "--family", "nope", "--out", str(tmp_path)]) == 2
    assert "unknown family 'nope'" in capsys.readouterr().out
