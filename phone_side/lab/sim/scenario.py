"""Scenarios as data: a JSON file describes the hallway, obstacles, start, goal and lighting.

Coordinates: x along the hallway (forward, metres from the start area), y across it (positive
= LEFT, so z is up), yaw counter-clockwise from +x. `load_scenario` validates every field and
raises ScenarioError with one line naming the file and the field; the schema is documented in
docs/simulator.md.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

from shared import CodriverError

SCENARIO_DIR = Path(__file__).parent / "scenarios"
LIGHTING_PRESETS = ("normal", "dim", "backlight", "coloured")
FLOOR_PATTERNS = ("tiles", "plain", "planks", "checker")
MOTION_MODES = ("once", "loop", "pingpong")

# Default size (metres) and colour (RGB 0..1) of each obstacle kind. Round kinds use radius_m,
# box kinds length_m (along their yaw) and width_m.
KINDS: dict[str, dict[str, Any]] = {
    "cone_large": {
        "shape": "round",
        "radius_m": 0.14,
        "height_m": 0.45,
        "color": (1.0, 0.42, 0.05),
    },
    "cone_small": {
        "shape": "round",
        "radius_m": 0.09,
        "height_m": 0.28,
        "color": (1.0, 0.42, 0.05),
    },
    "bin": {"shape": "round", "radius_m": 0.2, "height_m": 0.6, "color": (0.1, 0.3, 0.8)},
    "box": {
        "shape": "box",
        "length_m": 0.4,
        "width_m": 0.4,
        "height_m": 0.35,
        "color": (0.6, 0.42, 0.25),
    },
    "toy_car": {
        "shape": "box",
        "length_m": 0.5,
        "width_m": 0.28,
        "height_m": 0.2,
        "color": (0.85, 0.1, 0.1),
    },
    "pedestrian": {"shape": "round", "radius_m": 0.2, "height_m": 1.7, "color": (0.2, 0.55, 0.3)},
    "cylinder": {"shape": "round", "radius_m": 0.15, "height_m": 0.5, "color": (0.5, 0.55, 0.6)},
    "ball": {"shape": "round", "radius_m": 0.17, "height_m": 0.34, "color": (0.9, 0.8, 0.1)},
    "stool": {"shape": "round", "radius_m": 0.18, "height_m": 0.45, "color": (0.35, 0.22, 0.12)},
    "chair": {
        "shape": "box",
        "length_m": 0.42,
        "width_m": 0.42,
        "height_m": 0.85,
        "color": (0.25, 0.3, 0.45),
    },
    "table": {
        "shape": "box",
        "length_m": 0.6,
        "width_m": 0.5,
        "height_m": 0.55,
        "color": (0.55, 0.4, 0.25),
    },
    "box_stack": {
        "shape": "box",
        "length_m": 0.4,
        "width_m": 0.4,
        "height_m": 0.7,
        "color": (0.6, 0.42, 0.25),
    },
    "wall_segment": {
        "shape": "box",
        "length_m": 0.15,
        "width_m": 0.8,
        "height_m": 0.3,
        "color": (0.75, 0.72, 0.68),
    },
}
OBSTACLEKINDS = tuple(KINDS)


class ScenarioError(CodriverError, ValueError):
    """A scenario file is unreadable or a field is invalid; the message names file and field."""


@dataclass(frozen=True)
class Section:
    """From x_start_m on (to the next section), the hallway is width_m wide around center_y_m."""

    x_start_m: float
    width_m: float
    center_y_m: float = 0.0

    @property
    def left_y_m(self) -> float:
        return self.center_y_m + self.width_m / 2

    @property
    def right_y_m(self) -> float:
        return self.center_y_m - self.width_m / 2


@dataclass(frozen=True)
class Door:
    """A door drawn on a wall (visual only: distractor texture, no collision)."""

    x_m: float
    side: str  # "left" | "right"
    width_m: float = 0.9
    color: tuple[float, float, float] = (0.55, 0.35, 0.2)


WALL_RGB = (0.86, 0.85, 0.8)
FLOOR_RGB = (0.69, 0.65, 0.58)


@dataclass(frozen=True)
class Hallway:
    length_m: float
    sections: tuple[Section, ...]
    wall_height_m: float = 2.0
    doors: tuple[Door, ...] = ()
    wall_color: tuple[float, float, float] = WALL_RGB
    floor_color: tuple[float, float, float] = FLOOR_RGB
    floor_pattern: str = "tiles"

    def section_at(self, x_m: float) -> Section:
        current = self.sections[0]
        for section in self.sections:
            if section.x_start_m <= x_m:
                current = section
        return current

    def center_y_at(self, x_m: float) -> float:
        return self.section_at(x_m).center_y_m

    def walls_over(self, x0_m: float, x1_m: float) -> tuple[float, float]:
        """(right_y_m, left_y_m): the narrowest walls met anywhere in [x0_m, x1_m]."""
        right, left = -math.inf, math.inf
        for i, section in enumerate(self.sections):
            end = self.sections[i + 1].x_start_m if i + 1 < len(self.sections) else math.inf
            if section.x_start_m <= x1_m and end >= x0_m:
                right, left = max(right, section.right_y_m), min(left, section.left_y_m)
        return right, left

    def section_ends_m(self) -> list[tuple[Section, float, float]]:
        """Each section with its [start, end) x range, the last ending at length_m."""
        ends = [s.x_start_m for s in self.sections[1:]] + [self.length_m]
        return [(s, s.x_start_m, end) for s, end in zip(self.sections, ends, strict=True)]


@dataclass(frozen=True)
class Jitter:
    """Half-widths of the uniform random offsets added to the start pose at each reset."""

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_deg: float = 0.0


@dataclass(frozen=True)
class StartPose:
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_deg: float = 0.0
    jitter: Jitter = Jitter()


@dataclass(frozen=True)
class CameraMount:
    """How this scene's camera differs from the rig's: its mount and its sensor.

    height_m / pitch_deg: None keeps the car's own; fov_offset_deg is added to the rig's
    horizontal field of view; noise is the Gaussian sensor noise (sigma, 0..255 units);
    jpeg_quality re-encodes each frame (0: not at all).
    """

    height_m: float | None = None
    pitch_deg: float | None = None
    fov_offset_deg: float = 0.0
    noise: float = 0.0
    jpeg_quality: int = 0


@dataclass(frozen=True)
class Motion:
    """Scripted motion: from the obstacle's own position through `waypoints` at speed_mps.

    once: stop at the last waypoint; loop: jump back to the start; pingpong: walk back and forth.
    """

    waypoints: tuple[tuple[float, float], ...]
    speed_mps: float
    mode: str = "pingpong"
    start_delay_s: float = 0.0


@dataclass(frozen=True)
class Obstacle:
    """One obstacle. `name` ("cone_large#2": kind and index in the file) names it in outcomes."""

    name: str
    kind: str
    x_m: float
    y_m: float
    yaw_deg: float
    radius_m: float  # round kinds; for box kinds the half diagonal (a bounding circle)
    length_m: float  # box kinds (along yaw); for round kinds 2 * radius_m
    width_m: float
    height_m: float
    color: tuple[float, float, float]
    motion: Motion | None = None

    @property
    def shape(self) -> str:
        return str(KINDS[self.kind]["shape"])


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    hallway: Hallway
    start: StartPose
    goal_x_m: float
    timeout_s: float
    lighting: str
    obstacles: tuple[Obstacle, ...]
    source: str  # the file it came from
    camera: CameraMount = CameraMount()


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped in phone_side/lab/sim/scenarios/, sorted."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.json"))


def scenario_path(name_or_path: str | Path) -> Path:
    """The JSON file of a built-in name ("S010", "zigzag") or of a path."""
    path = Path(name_or_path)
    builtin = SCENARIO_DIR / f"{name_or_path}.json"
    if not path.suffix and builtin.is_file():
        path = builtin
    if not path.is_file():
        raise ScenarioError(
            f"{name_or_path}: no such scenario file or built-in (built-ins: "
            f"{', '.join(builtin_scenarios())})"
        )
    return path


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A built-in name ("S010", "zigzag") or a path to a JSON file -> validated Scenario."""
    path = scenario_path(name_or_path)
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ScenarioError(f"{path}: not valid JSON: {e}") from None
    return parse_scenario(data, source=str(path), default_name=path.stem)


def parse_scenario(data: Any, *, source: str, default_name: str) -> Scenario:
    """Validate a decoded JSON document; errors name `source` and the offending field."""
    r = _Reader(source)
    top = r.obj(data, "", required=("hallway", "goal_x_m"), optional=_TOP_OPTIONAL)
    hallway = _hallway(r, top["hallway"])
    start = _start(r, top.get("start", {}), hallway)
    goal_x_m = r.num(top["goal_x_m"], "goal_x_m", lo=start.x_m, hi=hallway.length_m)
    obstacles = tuple(
        _obstacle(r, item, f"obstacles[{i}]", i, hallway)
        for i, item in enumerate(r.arr(top.get("obstacles", []), "obstacles"))
    )
    lighting = top.get("lighting", "normal")
    if lighting not in LIGHTING_PRESETS:
        r.fail("lighting", f"must be one of {', '.join(LIGHTING_PRESETS)}, got {lighting!r}")
    name = top.get("name", default_name)
    if not isinstance(name, str) or not name:
        r.fail("name", "must be a non-empty string")
    description = top.get("description", "")
    if not isinstance(description, str):
        r.fail("description", "must be a string")
    default_timeout_s = 10.0 + 4.0 * (goal_x_m - start.x_m)
    timeout_s = r.num(top.get("timeout_s", default_timeout_s), "timeout_s", lo=0.1, hi=3600.0)
    camera = _camera(r, top.get("camera", {}))
    return Scenario(
        name, description, hallway, start, goal_x_m, timeout_s, lighting, obstacles, source, camera
    )


_TOP_OPTIONAL = ("name", "description", "start", "timeout_s", "lighting", "obstacles", "camera")


def _camera(r: _Reader, data: Any) -> CameraMount:
    c = r.obj(
        data, "camera", (), ("height_m", "pitch_deg", "fov_offset_deg", "noise", "jpeg_quality")
    )
    height_m = r.num(c["height_m"], "camera.height_m", lo=0.05, hi=1.5) if "height_m" in c else None
    pitch_deg = r.num(c["pitch_deg"], "camera.pitch_deg", -45.0, 20.0) if "pitch_deg" in c else None
    quality = r.num(c.get("jpeg_quality", 0), "camera.jpeg_quality", lo=0, hi=100)
    if quality != int(quality) or 0 < quality < 5:
        r.fail("camera.jpeg_quality", f"must be 0 (off) or an integer in [5, 100], got {quality:g}")
    return CameraMount(
        height_m,
        pitch_deg,
        r.num(c.get("fov_offset_deg", 0.0), "camera.fov_offset_deg", lo=-30.0, hi=30.0),
        r.num(c.get("noise", 0.0), "camera.noise", lo=0.0, hi=60.0),
        int(quality),
    )


def _hallway(r: _Reader, data: Any) -> Hallway:
    h = r.obj(data, "hallway", ("length_m", "sections"), _HALLWAY_OPTIONAL)
    length_m = r.num(h["length_m"], "hallway.length_m", lo=1.0, hi=200.0)
    sections: list[Section] = []
    for i, item in enumerate(r.arr(h["sections"], "hallway.sections", min_len=1)):
        f = f"hallway.sections[{i}]"
        s = r.obj(item, f, ("x_start_m", "width_m"), ("center_y_m",))
        x_start_m = r.num(s["x_start_m"], f"{f}.x_start_m", lo=0.0, hi=length_m)
        if i == 0 and x_start_m != 0.0:
            r.fail(f"{f}.x_start_m", "the first section must start at 0")
        if i > 0 and x_start_m <= sections[-1].x_start_m:
            r.fail(f"{f}.x_start_m", "sections must be in increasing x_start_m order")
        width_m = r.num(s["width_m"], f"{f}.width_m", lo=0.5, hi=20.0)
        center_y_m = r.num(s.get("center_y_m", 0.0), f"{f}.center_y_m", lo=-10.0, hi=10.0)
        sections.append(Section(x_start_m, width_m, center_y_m))
    wall_height_m = r.num(h.get("wall_height_m", 2.0), "hallway.wall_height_m", lo=0.3, hi=5.0)
    doors = []
    for i, item in enumerate(r.arr(h.get("doors", []), "hallway.doors")):
        f = f"hallway.doors[{i}]"
        d = r.obj(item, f, ("x_m", "side"), ("width_m", "color"))
        if d["side"] not in ("left", "right"):
            r.fail(f"{f}.side", f"must be 'left' or 'right', got {d['side']!r}")
        doors.append(
            Door(
                r.num(d["x_m"], f"{f}.x_m", lo=0.0, hi=length_m),
                d["side"],
                r.num(d.get("width_m", 0.9), f"{f}.width_m", lo=0.2, hi=5.0),
                r.color(d.get("color", Door.color), f"{f}.color"),
            )
        )
    pattern = h.get("floor_pattern", "tiles")
    if pattern not in FLOOR_PATTERNS:
        r.fail(
            "hallway.floor_pattern", f"must be one of {', '.join(FLOOR_PATTERNS)}, got {pattern!r}"
        )
    return Hallway(
        length_m,
        tuple(sections),
        wall_height_m,
        tuple(doors),
        r.color(h.get("wall_color", WALL_RGB), "hallway.wall_color"),
        r.color(h.get("floor_color", FLOOR_RGB), "hallway.floor_color"),
        pattern,
    )


_HALLWAY_OPTIONAL = ("wall_height_m", "doors", "wall_color", "floor_color", "floor_pattern")


def _start(r: _Reader, data: Any, hallway: Hallway) -> StartPose:
    s = r.obj(data, "start", (), ("x_m", "y_m", "yaw_deg", "jitter"))
    x_m = r.num(s.get("x_m", 0.0), "start.x_m", lo=0.0, hi=hallway.length_m)
    section = hallway.section_at(x_m)
    y_m = r.num(s.get("y_m", section.center_y_m), "start.y_m", section.right_y_m, section.left_y_m)
    yaw_deg = r.num(s.get("yaw_deg", 0.0), "start.yaw_deg", lo=-80.0, hi=80.0)
    j = r.obj(s.get("jitter", {}), "start.jitter", (), ("x_m", "y_m", "yaw_deg"))
    jitter = Jitter(
        r.num(j.get("x_m", 0.0), "start.jitter.x_m", lo=0.0, hi=5.0),
        r.num(j.get("y_m", 0.0), "start.jitter.y_m", lo=0.0, hi=5.0),
        r.num(j.get("yaw_deg", 0.0), "start.jitter.yaw_deg", lo=0.0, hi=45.0),
    )
    return StartPose(x_m, y_m, yaw_deg, jitter)


def _obstacle(r: _Reader, data: Any, f: str, index: int, hallway: Hallway) -> Obstacle:
    o = r.obj(data, f, ("type", "x_m", "y_m"), _OBSTACLE_OPTIONAL)
    kind = o["type"]
    if kind not in KINDS:
        r.fail(f"{f}.type", f"unknown type {kind!r} (expected one of {', '.join(OBSTACLEKINDS)})")
    d = KINDS[kind]
    x_m = r.num(o["x_m"], f"{f}.x_m", lo=0.0, hi=hallway.length_m)
    section = hallway.section_at(x_m)
    y_m = r.num(o["y_m"], f"{f}.y_m", lo=section.right_y_m, hi=section.left_y_m)
    height_m = r.num(o.get("height_m", d["height_m"]), f"{f}.height_m", lo=0.02, hi=3.0)
    color = r.color(o.get("color", d["color"]), f"{f}.color")
    yaw_deg = r.num(o.get("yaw_deg", 0.0), f"{f}.yaw_deg", lo=-360.0, hi=360.0)
    if d["shape"] == "round":
        for key in ("length_m", "width_m"):
            if key in o:
                r.fail(f"{f}.{key}", f"not used by round type {kind!r} (use radius_m)")
        radius_m = r.num(o.get("radius_m", d["radius_m"]), f"{f}.radius_m", lo=0.02, hi=2.0)
        length_m = width_m = 2 * radius_m
        if kind == "ball":
            if "height_m" in o:
                r.fail(f"{f}.height_m", "a ball is as high as it is wide (use radius_m)")
            height_m = length_m
    else:
        if "radius_m" in o:
            r.fail(f"{f}.radius_m", f"not used by box type {kind!r} (use length_m, width_m)")
        length_m = r.num(o.get("length_m", d["length_m"]), f"{f}.length_m", lo=0.02, hi=5.0)
        width_m = r.num(o.get("width_m", d["width_m"]), f"{f}.width_m", lo=0.02, hi=5.0)
        radius_m = math.hypot(length_m, width_m) / 2
    motion = _motion(r, o["motion"], f"{f}.motion", hallway) if "motion" in o else None
    return Obstacle(
        f"{kind}#{index}",
        kind,
        x_m,
        y_m,
        yaw_deg,
        radius_m,
        length_m,
        width_m,
        height_m,
        color,
        motion,
    )


_OBSTACLE_OPTIONAL = ("radius_m", "length_m", "width_m", "height_m", "color", "yaw_deg", "motion")


def _motion(r: _Reader, data: Any, f: str, hallway: Hallway) -> Motion:
    m = r.obj(data, f, ("waypoints", "speed_mps"), ("mode", "start_delay_s"))
    waypoints = []
    for i, point in enumerate(r.arr(m["waypoints"], f"{f}.waypoints", min_len=1)):
        p = r.arr(point, f"{f}.waypoints[{i}]", min_len=2, max_len=2)
        waypoints.append(
            (
                r.num(p[0], f"{f}.waypoints[{i}][0]", lo=0.0, hi=hallway.length_m),
                r.num(p[1], f"{f}.waypoints[{i}][1]", lo=-10.0, hi=10.0),
            )
        )
    speed_mps = r.num(m["speed_mps"], f"{f}.speed_mps", lo=0.01, hi=5.0)
    mode = m.get("mode", "pingpong")
    if mode not in MOTION_MODES:
        r.fail(f"{f}.mode", f"must be one of {', '.join(MOTION_MODES)}, got {mode!r}")
    delay_s = r.num(m.get("start_delay_s", 0.0), f"{f}.start_delay_s", lo=0.0, hi=3600.0)
    return Motion(tuple(waypoints), speed_mps, mode, delay_s)


class _Reader:
    """Field checks that raise ScenarioError("<file>: <field>: <problem>")."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, field: str, problem: str) -> NoReturn:
        where = f"{self.source}: {field}" if field else self.source
        raise ScenarioError(f"{where}: {problem}")

    def obj(
        self, data: Any, field: str, required: tuple[str, ...], optional: tuple[str, ...]
    ) -> dict[str, Any]:
        if not isinstance(data, dict):
            self.fail(field or "(top level)", f"must be an object, got {type(data).__name__}")
        prefix = f"{field}." if field else ""
        for key in required:
            if key not in data:
                self.fail(f"{prefix}{key}", "missing required field")
        for key in data:
            if key not in required and key not in optional:
                known = ", ".join(required + optional)
                self.fail(f"{prefix}{key}", f"unknown field (known: {known})")
        return data

    def arr(self, data: Any, field: str, min_len: int = 0, max_len: int = 10_000) -> list[Any]:
        if not isinstance(data, list):
            self.fail(field, f"must be a list, got {type(data).__name__}")
        if not min_len <= len(data) <= max_len:
            self.fail(field, f"must have {min_len}..{max_len} items, got {len(data)}")
        return data

    def num(self, value: Any, field: str, lo: float, hi: float) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(field, f"must be a number, got {value!r}")
        if not (math.isfinite(value) and lo <= value <= hi):
            self.fail(field, f"must be in [{lo:g}, {hi:g}], got {value!r}")
        return float(value)

    def color(self, value: Any, field: str) -> tuple[float, float, float]:
        items = self.arr(list(value) if isinstance(value, tuple) else value, field, 3, 3)
        r, g, b = (self.num(c, f"{field}[{i}]", 0.0, 1.0) for i, c in enumerate(items))
        return (r, g, b)
