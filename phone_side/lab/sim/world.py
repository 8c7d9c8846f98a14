"""The scenario built as PyBullet bodies in one client: hallway, obstacles, the ego car's box.

Visual parts and collision shapes are separate bodies: the renderer only sees the visuals
(cheap textured quads, cut in 2 m pieces so TinyRenderer culls what is behind the camera), the
contact check only sees the colliders. Everything takes `physicsClientId`, so several worlds
can live in one process.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from phone_side.car.dataset import LAYOUT_CLASSES
from phone_side.lab.sim.bullet import p
from phone_side.lab.sim.car import CAR, CarSpec
from phone_side.lab.sim.motion import pose_at
from phone_side.lab.sim.oracle import footprint
from phone_side.lab.sim.scenario import Door, Hallway, Obstacle, Scenario
from phone_side.lab.sim.textures import FLOOR_TILE_M, load_floor_texture

Vec3 = tuple[float, float, float]
_PIECE_M = 2.0
_WALL_THICK_M = 0.2
_BACK_WALL_X_M = -0.6
_BLACK = (0.08, 0.08, 0.08)
_BASEBOARD_RGB = (0.3, 0.28, 0.27)
_FLOOR, _WALL, _OBSTACLE = (LAYOUT_CLASSES.index(c) for c in ("floor", "wall", "obstacle"))


@dataclass
class _Part:
    body: int
    offset: Vec3  # in the obstacle's own frame
    quat: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)


@dataclass
class _Thing:
    """Something the car can hit: its collider, its visual parts and a 2D box that bounds it."""

    name: str
    collider: int
    box_m: tuple[float, float, float, float]  # x_min, x_max, y_min, y_max (whole path if moving)
    obstacle: Obstacle | None = None
    collider_z_m: float = 0.0
    parts: list[_Part] = field(default_factory=list)


class World:
    """One scenario in one physics client. Obstacles move only through set_time()."""

    def __init__(self, scenario: Scenario, client: int, lighting: str, car: CarSpec = CAR) -> None:
        self.client = client
        self.car = car
        hallway = scenario.hallway
        self.floor_texture = load_floor_texture(client, hallway.floor_color, hallway.floor_pattern)
        self._wall_rgb = hallway.wall_color  # plain: a wall texture costs ~1.5 ms a frame
        # A body without a visual shape is drawn with its collision shape; colliders get this
        # speck buried under the floor instead, so the camera sees only the visual parts.
        self._no_visual = p.createVisualShape(
            p.GEOM_BOX,
            halfExtents=(1e-3,) * 3,
            visualFramePosition=(0, 0, -1),
            physicsClientId=client,
        )
        self.things: list[_Thing] = []
        self._floor_bodies: list[int] = []  # the rest of what is drawn is a wall, or an obstacle
        self._obstacle_bodies: list[int] = []
        for obstacle in scenario.obstacles:
            self.things.append(self._obstacle(obstacle))
        self._hallway(scenario.hallway, lighting)
        half = (car.length_m / 2, car.width_m / 2, car.height_m / 2)
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
        self.car_body = self._collider(shape)
        self._moving = [t for t in self.things if t.obstacle is not None and t.obstacle.motion]
        self.set_time(0.0)
        self._classes = self._class_table()

    def _class_table(self) -> np.ndarray:
        """LAYOUT_CLASSES index by body id + 1 (a segmentation mask's -1 is what no body covers:
        the ceiling, counted as wall)."""
        table = np.full(p.getNumBodies(physicsClientId=self.client) + 1, _WALL, np.uint8)
        table[np.array(self._floor_bodies, int) + 1] = _FLOOR
        table[np.array(self._obstacle_bodies, int) + 1] = _OBSTACLE
        return table

    def classify(self, segmentation: np.ndarray) -> np.ndarray:
        """A renderer's segmentation mask (body ids) as LAYOUT_CLASSES indices, uint8."""
        classes: np.ndarray = self._classes[segmentation + 1]
        return classes

    # ---- per step -------------------------------------------------------------------------

    def set_time(self, t_s: float) -> None:
        """Put every moving obstacle where its script has it at t_s."""
        for thing in self._moving:
            assert thing.obstacle is not None
            self._place(thing, *pose_at(thing.obstacle, t_s))

    def first_contact(self, pose: tuple[float, float, float]) -> str | None:
        """Name of the first thing the car body touches at `pose` (obstacles before walls)."""
        x_m, y_m, yaw = pose
        z_m = self.car.ground_clearance_m + self.car.height_m / 2
        quat = p.getQuaternionFromEuler((0.0, 0.0, yaw))
        p.resetBasePositionAndOrientation(self.car_body, (x_m, y_m, z_m), quat, self.client)
        reach_m = math.hypot(self.car.length_m, self.car.width_m) / 2 + 0.05
        for thing in self.things:
            x0, x1, y0, y1 = thing.box_m
            if x_m + reach_m < x0 or x_m - reach_m > x1 or y_m + reach_m < y0 or y_m - reach_m > y1:
                continue
            if p.getClosestPoints(self.car_body, thing.collider, 0.0, physicsClientId=self.client):
                return thing.name
        return None

    def _place(self, thing: _Thing, x_m: float, y_m: float, yaw: float) -> None:
        quat = p.getQuaternionFromEuler((0.0, 0.0, yaw))
        pos = (x_m, y_m, thing.collider_z_m)
        p.resetBasePositionAndOrientation(thing.collider, pos, quat, self.client)
        c, s = math.cos(yaw), math.sin(yaw)
        for part in thing.parts:
            dx, dy, dz = part.offset
            world_pos = (x_m + c * dx - s * dy, y_m + s * dx + c * dy, dz)
            _, world_quat = p.multiplyTransforms((0, 0, 0), quat, (0, 0, 0), part.quat)
            p.resetBasePositionAndOrientation(part.body, world_pos, world_quat, self.client)

    # ---- building: obstacles --------------------------------------------------------------

    def _obstacle(self, o: Obstacle) -> _Thing:
        fp = footprint(o)
        box_m = (fp.x_min_m, fp.x_max_m, fp.y_min_m, fp.y_max_m)
        if o.kind.startswith("cone"):
            collider = self._collider_mesh(_frustum(o.radius_m, 0.02, 0.0, o.height_m)[0])
            thing = _Thing(o.name, collider, box_m, o)
        elif o.shape == "round":
            shape = p.createCollisionShape(
                p.GEOM_CYLINDER, radius=o.radius_m, height=o.height_m, physicsClientId=self.client
            )
            thing = _Thing(o.name, self._collider(shape), box_m, o, collider_z_m=o.height_m / 2)
        else:
            half = (o.length_m / 2, o.width_m / 2, o.height_m / 2)
            shape = p.createCollisionShape(
                p.GEOM_BOX, halfExtents=half, physicsClientId=self.client
            )
            thing = _Thing(o.name, self._collider(shape), box_m, o, collider_z_m=o.height_m / 2)
        _PART_BUILDERS[o.kind](self, thing, o)
        self._place(thing, *pose_at(o, 0.0))
        return thing

    def _cone_parts(self, thing: _Thing, o: Obstacle) -> None:
        r, h = o.radius_m, o.height_m
        self._part(thing, _mesh_shape(*_frustum(r, 0.012, 0.0, h)), o.color)
        band = _frustum(r * 0.62 + 0.004, r * 0.42 + 0.004, h * 0.45, h * 0.62)
        self._part(thing, _mesh_shape(*band), (0.97, 0.97, 0.95))
        base = (r * 1.2, r * 1.2, 0.01)
        dark = tuple(c * 0.7 for c in o.color)
        self._part(thing, (p.GEOM_BOX, {"halfExtents": base}), dark, (0.0, 0.0, 0.01))

    def _bin_parts(self, thing: _Thing, o: Obstacle) -> None:
        r, h = o.radius_m, o.height_m
        body = (p.GEOM_CYLINDER, {"radius": r, "length": h - 0.04})
        self._part(thing, body, o.color, (0.0, 0.0, (h - 0.04) / 2))
        lid = (p.GEOM_CYLINDER, {"radius": r + 0.015, "length": 0.04})
        self._part(thing, lid, tuple(c * 0.6 for c in o.color), (0.0, 0.0, h - 0.02))
        label = (p.GEOM_BOX, {"halfExtents": (0.005, r * 0.5, h * 0.12)})
        self._part(thing, label, (0.95, 0.95, 0.95), (-r - 0.002, 0.0, h * 0.6))

    def _box_parts(self, thing: _Thing, o: Obstacle) -> None:
        half = (o.length_m / 2, o.width_m / 2, o.height_m / 2)
        self._part(thing, (p.GEOM_BOX, {"halfExtents": half}), o.color, (0.0, 0.0, o.height_m / 2))
        tape = (p.GEOM_BOX, {"halfExtents": (o.length_m / 2 + 0.002, 0.03, 0.003)})
        self._part(thing, tape, (0.85, 0.78, 0.6), (0.0, 0.0, o.height_m))

    def _toy_car_parts(self, thing: _Thing, o: Obstacle) -> None:
        L, W, H = o.length_m, o.width_m, o.height_m
        wheel_r = H * 0.25
        chassis = (p.GEOM_BOX, {"halfExtents": (L / 2, W / 2, H * 0.25)})
        self._part(thing, chassis, o.color, (0.0, 0.0, wheel_r + H * 0.2))
        cabin = (p.GEOM_BOX, {"halfExtents": (L * 0.25, W * 0.42, H * 0.2)})
        self._part(thing, cabin, (0.15, 0.2, 0.3), (-L * 0.05, 0.0, wheel_r + H * 0.62))
        wheel = (p.GEOM_CYLINDER, {"radius": wheel_r, "length": 0.04})
        axle = p.getQuaternionFromEuler((math.pi / 2, 0.0, 0.0))
        for dx in (-L * 0.32, L * 0.32):
            for dy in (-W / 2, W / 2):
                self._part(thing, wheel, _BLACK, (dx, dy, wheel_r), axle)

    def _pedestrian_parts(self, thing: _Thing, o: Obstacle) -> None:
        k = o.height_m / 1.7
        leg = (p.GEOM_BOX, {"halfExtents": (0.06 * k, 0.06 * k, 0.42 * k)})
        for dy in (-0.08 * k, 0.08 * k):
            self._part(thing, leg, (0.15, 0.17, 0.35), (0.0, dy, 0.42 * k))
        torso = (p.GEOM_BOX, {"halfExtents": (0.11 * k, 0.2 * k, 0.3 * k)})
        self._part(thing, torso, o.color, (0.0, 0.0, 1.14 * k))
        head = (p.GEOM_SPHERE, {"radius": 0.11 * k})
        self._part(thing, head, (0.9, 0.74, 0.6), (0.0, 0.0, 1.57 * k))

    def _cylinder_parts(self, thing: _Thing, o: Obstacle) -> None:
        body = (p.GEOM_CYLINDER, {"radius": o.radius_m, "length": o.height_m})
        self._part(thing, body, o.color, (0.0, 0.0, o.height_m / 2))

    def _ball_parts(self, thing: _Thing, o: Obstacle) -> None:
        self._part(thing, (p.GEOM_SPHERE, {"radius": o.radius_m}), o.color, (0.0, 0.0, o.radius_m))

    def _block_parts(self, thing: _Thing, o: Obstacle) -> None:
        half = (o.length_m / 2, o.width_m / 2, o.height_m / 2)
        self._part(thing, (p.GEOM_BOX, {"halfExtents": half}), o.color, (0.0, 0.0, o.height_m / 2))

    def _stool_parts(self, thing: _Thing, o: Obstacle) -> None:
        r, h = o.radius_m, o.height_m
        seat = (p.GEOM_CYLINDER, {"radius": r, "length": 0.04})
        self._part(thing, seat, o.color, (0.0, 0.0, h - 0.02))
        leg = (p.GEOM_BOX, {"halfExtents": (0.015, 0.015, (h - 0.04) / 2)})
        for k in range(4):
            a = math.pi / 4 + k * math.pi / 2
            offset = (0.7 * r * math.cos(a), 0.7 * r * math.sin(a), (h - 0.04) / 2)
            self._part(thing, leg, tuple(c * 0.7 for c in o.color), offset)

    def _chair_parts(self, thing: _Thing, o: Obstacle) -> None:
        L, W, H = o.length_m, o.width_m, o.height_m
        seat_z = 0.53 * H
        seat = (p.GEOM_BOX, {"halfExtents": (L / 2, W / 2, 0.02)})
        self._part(thing, seat, o.color, (0.0, 0.0, seat_z))
        leg = (p.GEOM_BOX, {"halfExtents": (0.015, 0.015, seat_z / 2)})
        for dx in (-L / 2 + 0.02, L / 2 - 0.02):
            for dy in (-W / 2 + 0.02, W / 2 - 0.02):
                self._part(thing, leg, _BLACK, (dx, dy, seat_z / 2))
        back = (p.GEOM_BOX, {"halfExtents": (0.02, W / 2, (H - seat_z) / 2)})
        self._part(thing, back, o.color, (L / 2 - 0.02, 0.0, (H + seat_z) / 2))

    def _table_parts(self, thing: _Thing, o: Obstacle) -> None:
        L, W, H = o.length_m, o.width_m, o.height_m
        top = (p.GEOM_BOX, {"halfExtents": (L / 2, W / 2, 0.02)})
        self._part(thing, top, o.color, (0.0, 0.0, H - 0.02))
        leg = (p.GEOM_BOX, {"halfExtents": (0.02, 0.02, (H - 0.04) / 2)})
        legs = tuple(c * 0.6 for c in o.color)
        for dx in (-L / 2 + 0.04, L / 2 - 0.04):
            for dy in (-W / 2 + 0.04, W / 2 - 0.04):
                self._part(thing, leg, legs, (dx, dy, (H - 0.04) / 2))

    def _box_stack_parts(self, thing: _Thing, o: Obstacle) -> None:
        n = max(2, round(o.height_m / 0.3))
        h = o.height_m / n
        for k in range(n):
            shrink = 1.0 - 0.08 * k
            half = (o.length_m / 2 * shrink, o.width_m / 2 * shrink, h / 2 - 0.002)
            shade = tuple(c * (1.0 - 0.12 * (k % 2)) for c in o.color)
            box = (p.GEOM_BOX, {"halfExtents": half})
            self._part(thing, box, shade, (0.01 * (k % 2), 0.0, h * (k + 0.5)))

    def _part(
        self,
        thing: _Thing,
        shape: tuple[int, dict[str, Any]],
        color: Sequence[float],
        offset: Vec3 = (0.0, 0.0, 0.0),
        quat: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0),
    ) -> None:
        shape_type, kwargs = shape
        visual = p.createVisualShape(
            shape_type, rgbaColor=(*color, 1.0), physicsClientId=self.client, **kwargs
        )
        body = p.createMultiBody(0, -1, visual, physicsClientId=self.client)
        thing.parts.append(_Part(body, offset, quat))
        self._obstacle_bodies.append(body)

    def _collider_mesh(self, vertices: list[Vec3]) -> int:
        shape = p.createCollisionShape(p.GEOM_MESH, vertices=vertices, physicsClientId=self.client)
        return self._collider(shape)

    def _collider(self, shape: int, position: Vec3 = (0.0, 0.0, 0.0)) -> int:
        return int(
            p.createMultiBody(0, shape, self._no_visual, position, physicsClientId=self.client)
        )

    # ---- building: the hallway ------------------------------------------------------------

    def _hallway(self, hallway: Hallway, lighting: str) -> None:
        spans = hallway.section_ends_m()
        for i, (section, x0, x1) in enumerate(spans):
            for a, b in _pieces(x0, x1):
                r, left = section.right_y_m, section.left_y_m
                floor = [(a, r, 0.0), (b, r, 0.0), (b, left, 0.0), (a, left, 0.0)]
                self._quad(floor, (0.0, 0.0, 1.0), _floor_uv(floor), floor=True)
                for y_m, facing in ((left, -1.0), (r, 1.0)):
                    normal = (0.0, facing, 0.0)
                    wall = _wall_quad(a, b, y_m, 0.0, hallway.wall_height_m, facing)
                    self._quad(wall, normal, color=self._wall_rgb)
                    board = _wall_quad(a, b, y_m + 0.003 * facing, 0.0, 0.09, facing)
                    self._quad(board, normal, color=_BASEBOARD_RGB)
            self._wall_box("wall_left", x0, x1, section.left_y_m, section.left_y_m + _WALL_THICK_M)
            self._wall_box(
                "wall_right", x0, x1, section.right_y_m - _WALL_THICK_M, section.right_y_m
            )
            if i > 0:
                prev = spans[i - 1][0]
                self._step(x0, prev.left_y_m, section.left_y_m, "wall_left", hallway)
                self._step(x0, prev.right_y_m, section.right_y_m, "wall_right", hallway)
        right_m = min(s.right_y_m for s in hallway.sections) - _WALL_THICK_M
        left_m = max(s.left_y_m for s in hallway.sections) + _WALL_THICK_M
        length_m = hallway.length_m
        self._wall_box("wall_end", length_m, length_m + _WALL_THICK_M, right_m, left_m)
        self._wall_box("wall_back", _BACK_WALL_X_M - _WALL_THICK_M, _BACK_WALL_X_M, right_m, left_m)
        height_m = hallway.wall_height_m
        for x_m in (length_m, _BACK_WALL_X_M):
            end = [
                (x_m, right_m, 0.0),
                (x_m, left_m, 0.0),
                (x_m, left_m, height_m),
                (x_m, right_m, height_m),
            ]
            self._quad(end, (-1.0, 0.0, 0.0), color=self._wall_rgb, double_sided=True)
        last = hallway.sections[-1]
        self._window(length_m - 0.01, last.center_y_m, lighting == "backlight")
        for door in hallway.doors:
            section = hallway.section_at(door.x_m)
            y_m = section.left_y_m - 0.01 if door.side == "left" else section.right_y_m + 0.01
            self._door(door, y_m, hallway.wall_height_m)
        if lighting == "backlight":
            self._sun_patches(hallway)

    def _step(self, x_m: float, y_from: float, y_to: float, name: str, hallway: Hallway) -> None:
        if y_from == y_to:
            return
        lo, hi = min(y_from, y_to), max(y_from, y_to)
        h = hallway.wall_height_m
        step = [(x_m, lo, 0.0), (x_m, hi, 0.0), (x_m, hi, h), (x_m, lo, h)]
        self._quad(step, (1.0, 0.0, 0.0), color=self._wall_rgb, double_sided=True)
        self._wall_box(name, x_m - _WALL_THICK_M / 2, x_m + _WALL_THICK_M / 2, lo, hi)

    def _wall_box(self, name: str, x0: float, x1: float, y0: float, y1: float) -> None:
        half = ((x1 - x0) / 2, (y1 - y0) / 2, 0.5)
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=self.client)
        center = ((x0 + x1) / 2, (y0 + y1) / 2, 0.5)
        self.things.append(_Thing(name, self._collider(shape, center), (x0, x1, y0, y1)))

    def _window(self, x_m: float, y_m: float, glaring: bool) -> None:
        color = (1.0, 1.0, 1.0) if glaring else (0.78, 0.86, 0.95)
        frame = [
            (x_m, y_m - 0.75, 0.35),
            (x_m, y_m + 0.75, 0.35),
            (x_m, y_m + 0.75, 1.85),
            (x_m, y_m - 0.75, 1.85),
        ]
        self._quad(frame, (-1.0, 0.0, 0.0), color=(0.35, 0.35, 0.38))
        glass = [
            (x_m - 0.005, y_m - 0.68, 0.42),
            (x_m - 0.005, y_m + 0.68, 0.42),
            (x_m - 0.005, y_m + 0.68, 1.78),
            (x_m - 0.005, y_m - 0.68, 1.78),
        ]
        self._quad(glass, (-1.0, 0.0, 0.0), color=color)

    def _door(self, door: Door, y_m: float, wall_h_m: float) -> None:
        x_m, width_m, color = door.x_m, door.width_m, door.color
        top_m = min(2.0, wall_h_m - 0.05)
        inward = -0.005 if door.side == "left" else 0.005
        for w, top, dy, col in (
            (width_m + 0.1, top_m + 0.05, 0.0, (0.3, 0.3, 0.32)),
            (width_m, top_m, inward, color),
        ):
            a, b, y = x_m - w / 2, x_m + w / 2, y_m + dy
            panel = [(a, y, 0.0), (b, y, 0.0), (b, y, top), (a, y, top)]
            self._quad(panel, (0.0, 1.0, 0.0), color=col, double_sided=True)
        handle_y = y_m + 3 * inward
        handle = [
            (x_m + width_m * 0.35, handle_y, 0.95),
            (x_m + width_m * 0.42, handle_y, 0.95),
            (x_m + width_m * 0.42, handle_y, 1.0),
            (x_m + width_m * 0.35, handle_y, 1.0),
        ]
        self._quad(handle, (0.0, 1.0, 0.0), color=(0.8, 0.8, 0.75), double_sided=True)

    def _sun_patches(self, hallway: Hallway) -> None:
        """Bright floor reflections of the end window: the paper's glare failure case."""
        length_m = hallway.length_m
        for k, x_m in enumerate((length_m - 2.0, length_m - 5.0, length_m - 8.0)):
            if x_m < 1.0:
                continue
            c = hallway.center_y_at(x_m)
            w = 0.35 + 0.1 * k
            patch = [
                (x_m - 0.9, c - w, 0.002),
                (x_m + 0.9, c - w, 0.002),
                (x_m + 0.9, c + w, 0.002),
                (x_m - 0.9, c + w, 0.002),
            ]
            self._quad(patch, (0.0, 0.0, 1.0), color=(1.0, 0.98, 0.92), floor=True)

    def _quad(
        self,
        corners: list[Vec3],
        normal: Sequence[float],
        texture: list[tuple[float, float]] | None = None,
        color: Sequence[float] = (1.0, 1.0, 1.0),
        double_sided: bool = False,
        floor: bool = False,
    ) -> None:
        """A flat 4-corner polygon, plain `color`, or with the floor texture at these UVs;
        `floor`: part of the floor (else of a wall) in the layout."""
        indices = [0, 1, 2, 0, 2, 3] + ([0, 2, 1, 0, 3, 2] if double_sided else [])
        visual = p.createVisualShape(
            p.GEOM_MESH,
            vertices=corners,
            indices=indices,
            uvs=texture or [(0.0, 0.0)] * 4,
            normals=[tuple(normal)] * 4,
            rgbaColor=(*color, 1.0),
            physicsClientId=self.client,
        )
        body = p.createMultiBody(0, -1, visual, physicsClientId=self.client)
        if floor:
            self._floor_bodies.append(body)
        if texture is not None:
            p.changeVisualShape(
                body, -1, textureUniqueId=self.floor_texture, physicsClientId=self.client
            )


_PART_BUILDERS = {
    "bin": World._bin_parts,
    "box": World._box_parts,
    "cone_large": World._cone_parts,
    "cone_small": World._cone_parts,
    "pedestrian": World._pedestrian_parts,
    "toy_car": World._toy_car_parts,
    "cylinder": World._cylinder_parts,
    "ball": World._ball_parts,
    "stool": World._stool_parts,
    "chair": World._chair_parts,
    "table": World._table_parts,
    "box_stack": World._box_stack_parts,
    "wall_segment": World._block_parts,
}


def _floor_uv(corners: list[Vec3]) -> list[tuple[float, float]]:
    """Texture coordinates tied to world x, y, so tiles line up across floor pieces."""
    return [(x / FLOOR_TILE_M, y / FLOOR_TILE_M) for x, y, _ in corners]


def _pieces(x0: float, x1: float) -> list[tuple[float, float]]:
    n = max(1, math.ceil((x1 - x0) / _PIECE_M - 1e-9))
    step = (x1 - x0) / n
    return [(x0 + i * step, x0 + (i + 1) * step) for i in range(n)]


def _wall_quad(a: float, b: float, y_m: float, z0: float, z1: float, facing: float) -> list[Vec3]:
    """A wall piece wound so that its front faces +y (facing 1) or -y (facing -1): TinyRenderer
    culls back faces."""
    if facing < 0:
        return [(a, y_m, z0), (b, y_m, z0), (b, y_m, z1), (a, y_m, z1)]
    return [(a, y_m, z0), (a, y_m, z1), (b, y_m, z1), (b, y_m, z0)]


def _frustum(
    r0: float, r1: float, z0: float, z1: float, n: int = 16
) -> tuple[list[Vec3], list[int], list[Vec3]]:
    """Side of a truncated cone (vertices, triangle indices, per-vertex normals)."""
    slope = (r0 - r1) / (z1 - z0)
    vertices: list[Vec3] = []
    normals: list[Vec3] = []
    for i in range(n):
        a = 2 * math.pi * i / n
        c, s = math.cos(a), math.sin(a)
        norm = math.hypot(1.0, slope)
        for r, z in ((r0, z0), (r1, z1)):
            vertices.append((r * c, r * s, z))
            normals.append((c / norm, s / norm, slope / norm))
    indices: list[int] = []
    for i in range(n):
        j = (i + 1) % n
        a0, a1, b0, b1 = 2 * i, 2 * i + 1, 2 * j, 2 * j + 1
        indices += [a0, b0, b1, a0, b1, a1]
    return vertices, indices, normals


def _mesh_shape(
    vertices: list[Vec3], indices: list[int], normals: list[Vec3]
) -> tuple[int, dict[str, Any]]:
    return p.GEOM_MESH, {"vertices": vertices, "indices": indices, "normals": normals}
