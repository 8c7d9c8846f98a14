"""The recipe: scenes, collection, training and a DAgger round, end to end on a tiny budget."""

from __future__ import annotations

import json
import os
from dataclasses import replace
from pathlib import Path

from phone_side.car.dataset import load_dataset
from phone_side.car.policy.load import load_policy
from phone_side.lab.training.recipe import RECIPES, _checked, run_recipe, trained
from phone_side.lab.training.train import is_wait_route, state_path


def test_a_tiny_recipe_makes_a_model_with_dagger_data(tmp_path: Path) -> None:
    recipe = replace(RECIPES["smoke"], hz=5.0)
    report = run_recipe(recipe, tmp_path / "work", tmp_path / "model.pt", workers=1, threads=1)
    steps = [s["step"] for s in report["steps"]]
    assert steps == [
        "scenes round 0", "collect round 0", "train round 0",
        "scenes round 1 single", "scenes round 1 furnished", "collect dagger 1", "collect waits",
        "train round 1", "check round1",
    ]  # fmt: skip
    everything = load_dataset(tmp_path / "work" / "routes").routes
    # the last round drives its course advised 2 s late; a drive begins as a wait
    waits = [r for r in everything if is_wait_route(r)]
    assert waits and all(r.id.startswith("slow000_train-one-100.") for r in waits)
    routes = [r for r in everything if not is_wait_route(r)]
    # the MIDDLE route drives the LEFT and RIGHT routes' hall without its group
    scenes = {r.label.value: r.extra["scenario"] for r in routes if r.extra["driver"] == "expert"}
    assert scenes == {
        "LEFT": "train-single-000", "RIGHT": "train-single-000", "MIDDLE": "train-emptied-000"
    }  # fmt: skip
    assert all(r.layout is not None for r in routes)  # the simulator records what cells show
    drivers = {r.id: r.extra["driver"] for r in routes}
    assert sorted(drivers.values()) == ["expert"] * 3 + ["policy"] * 6
    assert all(i.startswith("dagger1_") for i, d in drivers.items() if d == "policy")
    # a round of two families is one collection, each family's routes after the one's before
    dagger = sorted((r.id, r.extra["scenario"]) for r in routes if r.extra["driver"] == "policy")
    assert [scene.split("-", 1)[1] for _, scene in dagger] == [
        "single-001", "single-001", "emptied-001", "furnished-002", "furnished-002",
        "furnished-emptied-002",
    ]  # fmt: skip
    policy = load_policy(tmp_path / "model.pt")
    assert policy.profile.name == "sim"
    check = json.loads((tmp_path / "work" / "recipe.json").read_text())["check"]
    assert check["courses"] == 1 and check["rounds"] == [1] and len(check["passed"]) == 1
    chosen = tmp_path / "work" / f"round{check['chosen']}.pt"  # the round that drove the most
    assert (tmp_path / "model.pt").read_bytes() == chosen.read_bytes()
    # a second run finds every step done, the checks too, and only copies the model again
    again = run_recipe(recipe, tmp_path / "work", tmp_path / "model.pt", workers=1, threads=1)
    assert [s["step"] for s in again["steps"]] == [
        "scenes round 0", "collect round 0", "scenes round 1 single", "scenes round 1 furnished",
        "collect dagger 1", "collect waits",
    ]  # fmt: skip


def test_a_round_is_trained_only_once_its_resumable_state_is_gone(tmp_path: Path) -> None:
    model = tmp_path / "round1.pt"
    assert not trained(model)
    model.write_bytes(b"the first epoch's weights")
    state_path(model).write_bytes(b"the state to resume from")
    assert not trained(model)  # interrupted mid-round: the recipe resumes it
    state_path(model).unlink()
    assert trained(model)


def test_a_check_is_reused_only_for_the_same_model_and_courses(tmp_path: Path) -> None:
    model, saved = tmp_path / "round1.pt", tmp_path / "round1.pt.check.json"
    model.write_bytes(b"weights")
    saved.write_text(json.dumps({"passed": 3, "failed": [], "courses": ["a", "b", "c"]}))
    assert _checked(saved, model, ["a", "b", "c"])
    assert not _checked(saved, model, ["a", "b", "c", "d"])  # the check has more courses now
    saved.write_text(json.dumps({"passed": 3, "failed": []}))  # from before courses were kept
    assert not _checked(saved, model, ["a", "b", "c"])
    saved.write_text(json.dumps({"passed": 3, "failed": [], "courses": ["a", "b", "c"]}))
    later = saved.stat().st_mtime + 10
    os.utime(model, (later, later))  # the model was trained again after its check
    assert not _checked(saved, model, ["a", "b", "c"])
