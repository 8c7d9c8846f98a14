"""Scene generator: ordinary scenario documents drawn from named families, a split and a seed.

Everything that is not the decision is drawn: obstacle kinds, sizes and colours, clusters of
1-4 things, hallway width (1.6-4 m), sections and jogs, wall and floor colours and patterns,
doors and things along the walls, the light, the camera mount and the sensor. The decision
stays the advisor's: every blocking group has free space on its wider side, and a generated
scene is kept only when the oracle-following expert drives it to the goal.

Splits never share a random stream (each draws from its own root), and appearance is split
too: train draws obstacle hues and kinds that validation and test never use, and the reverse,
so what test measures is generalization to looks the policy never saw.
"""

from __future__ import annotations

import colorsys
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from phone_side.lab.sim.scenario import KINDS, Scenario, ScenarioError, parse_scenario

SPLITS = ("train", "val", "test")
_SPLIT_ROOT = {"train": 101, "val": 202, "test": 303}
# Obstacle hue bands (fractions of the colour circle) and kinds, by split.
_HELD_OUT_HUES = ((0.14, 0.24), (0.44, 0.54), (0.74, 0.84))
_TRAIN_KINDS = ("cone_large", "cone_small", "box", "bin", "cylinder", "ball", "toy_car")
_TEST_KINDS = ("stool", "chair", "box_stack", "wall_segment", "cone_large", "bin")
# Train-only furniture: a top on legs, where the floor shows through; the held-out splits' stools
# and chairs are furniture of other shapes
_FURNITURE = ("table",)
_SCALE = (0.75, 1.35)  # sizes are the kind's default times this
MIN_GAP_M = 0.62  # the car (0.2 m) with 0.21 m to spare on each side
MARGIN_M = 0.25  # a course's wider side is wider by this much
_MAX_TRIES = 40  # draws of one (family, split, seed) until the expert passes


@dataclass(frozen=True)
class Family:
    """What a family's scenes hold: how many blocking groups, and any fixed look."""

    description: str
    groups: tuple[int, int]  # inclusive range of blocking groups
    width_m: tuple[float, float] = (1.8, 3.6)
    lighting: str | None = None  # None: drawn
    both_sides_free: bool = False  # the paper's training scenes: LEFT and RIGHT both pass
    mirrored: bool = False
    emptied: str | None = None  # the scene of this family and seed with its group taken away
    # both-sides-free groups: how far off the centre line they may sit (both gaps stay wide)
    off_centre_m: float = 0.15
    # things along the walls may stand beside a group too, clear of the expert's path round it
    things_by_groups: bool = False
    furniture: float = 0.0  # train split: the chance that a thing is _FURNITURE


FAMILIES: dict[str, Family] = {
    "single": Family("one group ahead, both sides free (LEFT / RIGHT routes)", (1, 1),
                     both_sides_free=True),
    "empty": Family("no blocking group: things along the walls only (MIDDLE routes)", (0, 0)),
    "emptied": Family("the `single` scene of the same seed without its group (MIDDLE routes in "
                      "the same hall)", (0, 0), emptied="single"),
    "cluttered": Family("one group ahead, both sides free, up to 0.5 m off the centre line, "
                        "things along the walls beside it too (LEFT / RIGHT routes)", (1, 1),
                        both_sides_free=True, off_centre_m=0.5, things_by_groups=True),
    "cluttered-emptied": Family("the `cluttered` scene of the same seed without its group "
                                "(MIDDLE routes in the same hall)", (0, 0), emptied="cluttered"),
    "furnished": Family("`cluttered`, with half of the things tables in the train split "
                        "(LEFT / RIGHT routes)", (1, 1), both_sides_free=True, off_centre_m=0.5,
                        things_by_groups=True, furniture=0.5),
    "furnished-emptied": Family("the `furnished` scene of the same seed without its group "
                                "(MIDDLE routes in the same hall)", (0, 0), emptied="furnished"),
    "one": Family("a course with one blocking group", (1, 1)),
    "two": Family("a course with two blocking groups", (2, 2)),
    "three": Family("a course with three blocking groups", (3, 3)),
    "mirror": Family("the `two` course of the same seed, mirrored left for right", (2, 2),
                     mirrored=True),
    "narrow": Family("a narrow hall (1.6-2.0 m) with one or two groups", (1, 2), (1.6, 2.0)),
    "wide": Family("a wide hall (3.4-4.0 m) with one or two groups", (1, 2), (3.4, 4.0)),
    "dim": Family("one to three groups in dim light", (1, 3), lighting="dim"),
    "backlight": Family("one to three groups against a bright window", (1, 3),
                        lighting="backlight"),
}  # fmt: skip


class GenerateError(ScenarioError):
    """No passable scene came out of a family, split and seed (or a name is unknown)."""


def generate(family: str, split: str, seed: int, check: bool = True) -> dict[str, Any]:
    """The scenario document (a JSON-able dict) for this family, split and seed.

    check: keep drawing (up to _MAX_TRIES) until the oracle-following expert reaches the goal.
    """
    if family not in FAMILIES:
        raise GenerateError(f"unknown family {family!r}; known: {', '.join(FAMILIES)}")
    if split not in SPLITS:
        raise GenerateError(f"unknown split {split!r}; known: {', '.join(SPLITS)}")
    from phone_side.lab.sim.expert import expert_run

    fam = FAMILIES[family]
    name = f"{split}-{family}-{seed:03d}"
    if fam.emptied:
        doc = without_blocking(generate(fam.emptied, split, seed, check))
        doc["name"] = name
        doc["description"] = f"generated: {fam.description} ({split} split, seed {seed})"
        return doc
    for attempt in range(_MAX_TRIES):
        base = "two" if fam.mirrored else family
        rng = np.random.default_rng([_SPLIT_ROOT[split], _stable(base), seed, attempt])
        doc, n_blocking = _Drawer(rng, split, FAMILIES[base]).scene(name)
        if fam.mirrored:
            doc = mirror(doc)
        doc["description"] = f"generated: {fam.description} ({split} split, seed {seed})"
        scenario = parse_scenario(doc, source=name, default_name=name)
        if not _decision_clear(scenario, fam, n_blocking):
            continue
        if not check:
            return doc
        _, outcome = expert_run(scenario, seed=0)
        if outcome is not None and outcome.success:
            return doc
    raise GenerateError(f"{name}: no passable scene in {_MAX_TRIES} draws")


def emptied_twin(family: str) -> str:
    """The family whose scenes are `family`'s without their group (`single` -> `emptied`)."""
    for name, fam in FAMILIES.items():
        if fam.emptied == family:
            return name
    raise GenerateError(f"family {family!r} has no emptied twin")


def write_scenes(out: Path, family: str, split: str, seeds: range) -> list[Path]:
    """Write one file per seed (`<split>-<family>-<seed>.json`) into `out`; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for seed in seeds:
        doc = generate(family, split, seed)
        path = out / f"{doc['name']}.json"
        path.write_text(json.dumps(doc, indent=1) + "\n")
        paths.append(path)
    return paths


def _copied(doc: dict[str, Any]) -> dict[str, Any]:
    """A deep copy as JSON holds it (tuples become lists, as in a written file)."""
    copied: dict[str, Any] = json.loads(json.dumps(doc))
    return copied


def mirror(doc: dict[str, Any]) -> dict[str, Any]:
    """The same scene with left and right swapped (y -> -y, sides and yaws mirrored)."""
    doc = _copied(doc)
    for section in doc["hallway"]["sections"]:
        section["center_y_m"] = -section.get("center_y_m", 0.0)
    for door in doc["hallway"].get("doors", []):
        door["side"] = "right" if door["side"] == "left" else "left"
    doc["start"]["y_m"] = -doc["start"].get("y_m", 0.0)
    doc["start"]["yaw_deg"] = -doc["start"].get("yaw_deg", 0.0)
    for o in doc.get("obstacles", []):
        o["y_m"], o["yaw_deg"] = -o["y_m"], -o.get("yaw_deg", 0.0)
    return doc


def without_blocking(doc: dict[str, Any]) -> dict[str, Any]:
    """The same scene with every obstacle of a blocking group taken away: the hall, its light,
    camera and the things along its walls stay, so only the obstacles tell the two apart."""
    from phone_side.lab.sim.oracle import obstacle_groups

    scenario = parse_scenario(doc, source=doc["name"], default_name=doc["name"])
    blocking = {m.name for g in obstacle_groups(scenario) if g.blocking for m in g.members}
    doc = _copied(doc)
    doc["obstacles"] = [
        o for o, parsed in zip(doc["obstacles"], scenario.obstacles, strict=True)
        if parsed.name not in blocking
    ]  # fmt: skip
    return doc


def _decision_clear(scenario: Scenario, family: Family, n_blocking: int) -> bool:
    """Every drawn group blocks and has a passable side: both sides at least MIN_GAP_M for the
    training family, else the wider side by at least MARGIN_M (the decision is not a coin toss)."""
    from phone_side.lab.sim.oracle import obstacle_groups

    blocking = [g for g in obstacle_groups(scenario) if g.blocking]
    if len(blocking) != n_blocking:
        return False
    for g in blocking:
        left = g.left.width_m if g.left else 0.0
        right = g.right.width_m if g.right else 0.0
        if family.both_sides_free:
            if min(left, right) < MIN_GAP_M:
                return False
        elif max(left, right) < MIN_GAP_M or abs(left - right) < MARGIN_M:
            return False
    return True


def _stable(text: str) -> int:
    """A hash of a name that is the same in every process (Python's hash() is salted)."""
    return sum((i + 1) * ord(c) for i, c in enumerate(text))


class _Drawer:
    """One draw of a scene from a family; every random choice goes through self.rng."""

    def __init__(self, rng: np.random.Generator, split: str, family: Family) -> None:
        self.rng, self.family = rng, family
        self.held_out = split != "train"

    def u(self, lo: float, hi: float) -> float:
        return float(self.rng.uniform(lo, hi))

    def pick(self, items: tuple[Any, ...] | list[Any]) -> Any:
        return items[int(self.rng.integers(len(items)))]

    # ---- the whole scene ------------------------------------------------------------------

    def scene(self, name: str) -> tuple[dict[str, Any], int]:
        """The document and how many blocking groups it was drawn with."""
        fam = self.family
        n_groups = int(self.rng.integers(fam.groups[0], fam.groups[1] + 1))
        width_m = round(self.u(*fam.width_m), 2)
        start_x_m = 0.3
        first_m = self.u(2.6, 3.6)  # the first group's centre, from the start
        spacing = [self.u(3.2, 4.4) for _ in range(max(0, n_groups - 1))]
        group_x = [start_x_m + first_m + sum(spacing[:i]) for i in range(n_groups)]
        end_m = (group_x[-1] if group_x else start_x_m + self.u(3.0, 5.0)) + self.u(2.2, 3.0)
        length_m = round(end_m + 1.0, 2)
        sections = self.sections(length_m, width_m, group_x)
        hallway = {
            "length_m": length_m,
            "sections": sections,
            "wall_height_m": round(self.u(1.6, 2.6), 2),
            "wall_color": self.surface_colour(0.55, 0.95),
            "floor_color": self.surface_colour(0.35, 0.8),
            "floor_pattern": self.pick(("tiles", "plain", "planks", "checker")),
            "doors": self.doors(length_m),
        }
        groups = [self.group(x_m, _section_at(sections, x_m)) for x_m in group_x]
        obstacles = [thing for group in groups for thing in group]
        obstacles += self.wall_things(length_m, sections, dict(zip(group_x, groups, strict=True)))
        doc = {
            "name": name,
            "hallway": hallway,
            "start": {
                "x_m": start_x_m,
                "y_m": sections[0]["center_y_m"],
                "yaw_deg": 0.0,
                "jitter": {"x_m": 0.1, "y_m": round(min(0.12, width_m / 10), 3), "yaw_deg": 4.0},
            },
            "goal_x_m": round(end_m, 2),
            "lighting": fam.lighting or self.lighting(),
            "camera": self.camera(),
            "obstacles": obstacles,
        }
        return doc, n_groups

    def sections(
        self, length_m: float, width_m: float, group_x: list[float]
    ) -> list[dict[str, Any]]:
        """One to three sections; a change (width and a jog of the centre line) falls between
        groups, never within 1.5 m of one."""
        sections = [{"x_start_m": 0.0, "width_m": width_m, "center_y_m": 0.0}]
        lo, hi = self.family.width_m
        for _ in range(int(self.rng.integers(0, 3))):
            x_lo_m = sections[-1]["x_start_m"] + 2.0
            if x_lo_m >= length_m - 1.0:
                break
            x_m = round(self.u(x_lo_m, length_m - 1.0), 2)
            if any(abs(x_m - g) < 1.5 for g in group_x):
                continue
            w = round(min(hi, max(lo, width_m + self.u(-0.5, 0.6))), 2)
            jog = round(self.u(-0.25, 0.25), 2)
            sections.append({"x_start_m": x_m, "width_m": w, "center_y_m": jog})
        return sections

    def doors(self, length_m: float) -> list[dict[str, Any]]:
        doors = []
        for x_m in np.arange(self.u(0.8, 2.5), length_m - 0.6, self.u(2.0, 4.0)):
            if self.rng.random() < 0.7:
                doors.append(
                    {
                        "x_m": round(float(x_m), 2),
                        "side": self.pick(("left", "right")),
                        "width_m": round(self.u(0.7, 1.2), 2),
                        "color": self.surface_colour(0.2, 0.7),
                    }
                )
        return doors

    def group(self, x_m: float, section: dict[str, Any]) -> list[dict[str, Any]]:
        """A cluster of 1-4 things around (x_m, y) that blocks the centre line and leaves a
        clear wider side (or, for the training family, both sides free)."""
        half_w = section["width_m"] / 2
        center = section["center_y_m"]
        n = int(self.rng.choice([1, 1, 2, 2, 3, 4]))
        things = [self.thing() for _ in range(n)]
        spread_m = 0.25 * (n - 1)
        if self.family.both_sides_free:
            # both gaps at least 0.65 m: the cluster sits near the centre line
            room = min(max(0.0, half_w - 0.65 - spread_m / 2 - 0.25), self.family.off_centre_m)
            y_m = center + self.u(-room, room)
        else:
            # off the centre line to one side: the other side is clearly the wider gap
            side = 1.0 if self.rng.random() < 0.5 else -1.0
            y_m = center + side * self.u(0.1, max(0.11, min(0.5, half_w - 0.75)))
        placed = []
        for i, thing in enumerate(things):
            dx = self.u(-0.25, 0.25) if n > 1 else 0.0
            dy = (i - (n - 1) / 2) * 0.28 + self.u(-0.05, 0.05)
            thing["x_m"] = round(x_m + dx, 3)
            thing["y_m"] = round(
                min(center + half_w - 0.3, max(center - half_w + 0.3, y_m + dy)), 3
            )
            placed.append(thing)
        return placed

    def wall_things(
        self,
        length_m: float,
        sections: list[dict[str, Any]],
        groups: dict[float, list[dict[str, Any]]],
    ) -> list[dict[str, Any]]:
        """Things along the walls (not blocking). Most families keep them 2.6 m away from every
        group (`groups`: the things of each, by its x), so that no swerve meets them; with
        `things_by_groups` one may stand beside a group where it leaves the expert's path round
        that group 0.12 m clear (real halls have bins just past the obstacle)."""
        things = []
        by_groups = self.family.things_by_groups
        for _ in range(int(self.rng.integers(0, 6 if by_groups else 4))):
            x_m = self.u(1.5, length_m - 0.5)
            near = [group for g, group in groups.items() if abs(x_m - g) < 2.6]
            if near and not by_groups:
                continue
            section = _section_at(sections, x_m)
            side = 1.0 if self.rng.random() < 0.5 else -1.0
            thing = self.thing(max_radius_m=0.18)
            reach = _half_size(thing)
            thing["x_m"] = round(x_m, 3)
            wall = section["center_y_m"] + side * section["width_m"] / 2
            thing["y_m"] = round(wall - side * (reach + 0.03), 3)
            inner_m = side * (thing["y_m"] - section["center_y_m"]) - reach
            path_m = max((_path_reach(group, side, section) for group in near), default=0.0)
            if inner_m > max(0.45, path_m + 0.12):
                things.append(thing)
        return things

    # ---- looks ----------------------------------------------------------------------------

    def thing(self, max_radius_m: float = 1.0) -> dict[str, Any]:
        if self.held_out:
            kind = self.pick(_TEST_KINDS)
        elif self.family.furniture and self.rng.random() < self.family.furniture:
            kind = self.pick(_FURNITURE)
        else:
            kind = self.pick(_TRAIN_KINDS)
        d = KINDS[kind]
        k = self.u(*_SCALE)
        thing: dict[str, Any] = {"type": kind, "color": self.obstacle_colour()}
        if d["shape"] == "round":
            thing["radius_m"] = round(min(max_radius_m, d["radius_m"] * k), 3)
        else:
            thing["length_m"] = round(d["length_m"] * k, 3)
            thing["width_m"] = round(min(2 * max_radius_m, d["width_m"] * k), 3)
            thing["yaw_deg"] = round(self.u(-25.0, 25.0), 1)
        if kind != "ball":
            thing["height_m"] = round(d["height_m"] * self.u(*_SCALE), 3)
        return thing

    def obstacle_colour(self) -> list[float]:
        """Train: hues outside the held-out bands, and greys; validation and test: inside them."""
        if not self.held_out and self.rng.random() < 0.15:
            v = self.u(0.15, 0.9)
            return [round(v, 3)] * 3
        while True:
            hue = self.u(0.0, 1.0)
            inside = any(lo <= hue < hi for lo, hi in _HELD_OUT_HUES)
            if inside == self.held_out:
                break
        rgb = colorsys.hsv_to_rgb(hue, self.u(0.55, 1.0), self.u(0.45, 1.0))
        return [round(c, 3) for c in rgb]

    def surface_colour(self, v_lo: float, v_hi: float) -> list[float]:
        """Walls, floors and doors: any hue, mostly muted."""
        rgb = colorsys.hsv_to_rgb(self.u(0.0, 1.0), self.u(0.0, 0.35), self.u(v_lo, v_hi))
        return [round(c, 3) for c in rgb]

    def lighting(self) -> str:
        return str(
            self.rng.choice(["normal", "dim", "backlight", "coloured"], p=[0.4, 0.2, 0.2, 0.2])
        )

    def camera(self) -> dict[str, Any]:
        """A phone on an OpenBot mount: 0.14-0.24 m up, 2-11 degrees down, FOV within +-4
        degrees of the rig's; sensor noise, and JPEG artefacts half of the time."""
        return {
            "height_m": round(self.u(0.14, 0.24), 3),
            "pitch_deg": round(-self.u(2.0, 11.0), 1),
            "fov_offset_deg": round(self.u(-4.0, 4.0), 1),
            "noise": round(self.u(0.0, 6.0), 1),
            "jpeg_quality": int(self.rng.integers(40, 96)) if self.rng.random() < 0.5 else 0,
        }


def _section_at(sections: list[dict[str, Any]], x_m: float) -> dict[str, Any]:
    current = sections[0]
    for s in sections:
        if s["x_start_m"] <= x_m:
            current = s
    return current


def _path_reach(group: list[dict[str, Any]], side: float, section: dict[str, Any]) -> float:
    """How far from the centre line, on `side` (+1 left, -1 right), the car's outer edge comes
    when the expert passes `group` on that side (the expert's pass line: expert.py)."""
    from phone_side.lab.sim.car import CAR
    from phone_side.lab.sim.expert import PASS_CLEARANCE_M

    centre_m, wall_m = float(section["center_y_m"]), float(section["width_m"]) / 2
    edge_m = max(side * (float(t["y_m"]) - centre_m) + _half_size(t) for t in group)
    return min(edge_m + PASS_CLEARANCE_M, (edge_m + wall_m) / 2) + CAR.width_m / 2


def _half_size(thing: dict[str, Any]) -> float:
    if "radius_m" in thing:
        return float(thing["radius_m"])
    return math.hypot(thing["length_m"], thing["width_m"]) / 2
