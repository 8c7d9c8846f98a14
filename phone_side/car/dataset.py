"""The driving dataset on disk: routes of (image, t_ns, steering, throttle) with a route label.

One format for every producer (the simulator's collector, the car's recorder, the OpenBot
importer) and one reader for training. Layout (documented in docs/dataset.md):

    DIR/<route_id>/route.json    label, source, camera_profile, extra, complete, frames
    DIR/<route_id>/frames.csv    frame,t_ns,steering,throttle (one row per image, appended live)
    DIR/<route_id>/images/000000.jpg
    DIR/<route_id>/geometry.csv  optional: frame + GEOMETRY_FIELDS (the simulator's ground truth)
    DIR/<route_id>/layout.npy    optional: (frames, *LAYOUT_HW) uint8 LAYOUT_CLASSES (the same)

A route is complete only when its writer closed normally; readers skip incomplete routes and
count them. Anything corrupt or missing raises DatasetError naming the file.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import cv2
import numpy as np

from shared import CodriverError, Command

FORMAT_NAME = "codriver-route"
FORMAT_VERSION = 1
CSV_HEADER = ("frame", "t_ns", "steering", "throttle")
# Where the car stood in the scene when the frame was taken (a simulator knows; a car does not):
# offset from the hall's centre line and heading against its axis (positive: left), distance
# to the next obstacle group not yet passed (capped) and that group's centre across the hall
# from the car. Training uses them as auxiliary targets (docs/policy.md).
GEOMETRY_FIELDS = ("offset_m", "yaw_rad", "group_dx_m", "group_dy_m")
GEOMETRY_HEADER = ("frame", *GEOMETRY_FIELDS)
# What each part of the policy's input shows (a simulator knows; a car does not): one class
# per cell of a LAYOUT_HW grid over the 320x160 input (8x8 pixels a cell). Training uses it as
# a dense target (the layout head the policy decides from, or an auxiliary one): the classes,
# unlike their colours, do not change from hall to hall.
LAYOUT_CLASSES = ("floor", "wall", "obstacle")
LAYOUT_HW = (20, 40)
ROUTE_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,127}$")
_FLUSH_EVERY_S = 1.0


class DatasetError(CodriverError):
    """A dataset file is missing, corrupt or inconsistent; the message names the file."""


def image_name(frame: int) -> str:
    """File name of frame `frame` inside `images/`."""
    return f"{frame:06d}.jpg"


def _write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


class RouteWriter:
    """Writes one route; use as a context manager so the route is marked complete on clean exit.

    Rows are flushed at least once a second, so a crash loses at most the last second of rows;
    images are written before their row, so every row on disk has its image.
    """

    def __init__(
        self,
        root: str | Path,
        route_id: str,
        *,
        label: Command,
        source: str,
        camera_profile: str,
        extra: dict[str, Any] | None = None,
        jpeg_quality: int = 90,
    ) -> None:
        if not ROUTE_ID.match(route_id):
            raise ValueError(f"route_id {route_id!r} must match {ROUTE_ID.pattern}")
        if not 1 <= jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in 1..100, got {jpeg_quality}")
        self.dir = Path(root) / route_id
        self.route_id = route_id
        self.label = Command(label)
        self.meta: dict[str, Any] = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "route_id": route_id,
            "label": self.label.value,
            "source": source,
            "camera_profile": camera_profile,
            "extra": dict(extra or {}),
            "complete": False,
            "frames": 0,
        }
        json.dumps(self.meta)  # fail now, not at close, if `extra` is not JSON-serialisable
        self._jpeg_params = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality]
        self._frames = 0
        self._last_t_ns: int | None = None
        self._csv_file: Any = None
        self._geometry_file: Any = None  # opened by the first add() that gives geometry
        self._layouts: list[np.ndarray] = []  # written as layout.npy when the route closes
        self._last_flush_s = 0.0

    def __enter__(self) -> RouteWriter:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close(complete=exc_type is None)

    def open(self) -> None:
        """Create the route folder; refuses to overwrite an existing route."""
        if self.dir.exists():
            raise FileExistsError(f"route folder already exists: {self.dir}")
        (self.dir / "images").mkdir(parents=True)
        _write_json_atomic(self.dir / "route.json", self.meta)
        self._csv_file = open(self.dir / "frames.csv", "w", newline="")  # noqa: SIM115
        self._csv = csv.writer(self._csv_file)
        self._csv.writerow(CSV_HEADER)
        self._csv_file.flush()
        self._last_flush_s = time.monotonic()

    @property
    def frames(self) -> int:
        return self._frames

    def add(
        self,
        image_rgb: np.ndarray,
        t_ns: int,
        steering: float,
        throttle: float,
        geometry: tuple[float, ...] | None = None,
        layout: np.ndarray | None = None,
    ) -> None:
        """Append one frame. image_rgb: (H, W, 3) uint8 RGB; t_ns strictly increasing.
        geometry: GEOMETRY_FIELDS for this frame; layout: LAYOUT_HW uint8 LAYOUT_CLASSES
        indices; each given for every frame of a route or for none."""
        if self._csv_file is None:
            raise RuntimeError("RouteWriter.add() before open() or after close()")
        if (geometry is not None) != (self._geometry_file is not None) and self._frames:
            raise ValueError("geometry must be given for every frame of a route or for none")
        if (layout is not None) != bool(self._layouts) and self._frames:
            raise ValueError("layout must be given for every frame of a route or for none")
        if layout is not None:
            _check_layout(layout, "layout")
        if geometry is not None and (
            len(geometry) != len(GEOMETRY_FIELDS) or not all(map(math.isfinite, geometry))
        ):
            raise ValueError(f"geometry must be {len(GEOMETRY_FIELDS)} finite numbers: {geometry}")
        if image_rgb.dtype != np.uint8 or image_rgb.ndim != 3 or image_rgb.shape[2] != 3:
            raise ValueError(
                f"image must be (H, W, 3) uint8, got {image_rgb.shape} {image_rgb.dtype}"
            )
        if self._last_t_ns is not None and t_ns <= self._last_t_ns:
            raise ValueError(f"t_ns must increase: {t_ns} after {self._last_t_ns}")
        if not (math.isfinite(steering) and -1.0 <= steering <= 1.0):
            raise ValueError(f"steering must be in [-1, 1], got {steering}")
        if not (math.isfinite(throttle) and 0.0 <= throttle <= 1.0):
            raise ValueError(f"throttle must be in [0, 1], got {throttle}")
        path = self.dir / "images" / image_name(self._frames)
        bgr = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR)
        if not cv2.imwrite(str(path), bgr, self._jpeg_params):
            raise DatasetError(f"could not write image {path}")
        self._csv.writerow((self._frames, int(t_ns), f"{steering:.6f}", f"{throttle:.6f}"))
        if geometry is not None:
            if self._geometry_file is None:
                self._geometry_file = open(self.dir / "geometry.csv", "w", newline="")  # noqa: SIM115
                self._geometry_csv = csv.writer(self._geometry_file)
                self._geometry_csv.writerow(GEOMETRY_HEADER)
            self._geometry_csv.writerow((self._frames, *(f"{v:.4f}" for v in geometry)))
        if layout is not None:
            self._layouts.append(layout.copy())
        self._frames += 1
        self._last_t_ns = int(t_ns)
        now_s = time.monotonic()
        if now_s - self._last_flush_s >= _FLUSH_EVERY_S:
            self._flush()
            self._last_flush_s = now_s

    def _flush(self) -> None:
        self._csv_file.flush()
        if self._geometry_file is not None:
            self._geometry_file.flush()

    def close(self, complete: bool = True) -> None:
        """Flush and close; `complete=False` (an exception) leaves the route marked incomplete."""
        if self._csv_file is None:
            return
        self._csv_file.close()
        self._csv_file = None
        if self._geometry_file is not None:
            self._geometry_file.close()
            self._geometry_file = None
        if self._layouts:
            np.save(self.dir / "layout.npy", np.stack(self._layouts))
            self._layouts = []
        self.meta["frames"] = self._frames
        self.meta["complete"] = bool(complete)
        _write_json_atomic(self.dir / "route.json", self.meta)


@dataclass(frozen=True)
class RouteFrame:
    """One sample: where its image is and the expert's action at that time."""

    image_path: Path
    t_ns: int
    steering: float
    throttle: float


@dataclass(frozen=True)
class Route:
    id: str
    label: Command
    source: str
    camera_profile: str
    extra: dict[str, Any]
    frames: list[RouteFrame]
    dir: Path
    geometry: np.ndarray | None = None  # (frames, len(GEOMETRY_FIELDS)) float32, if recorded
    layout: np.ndarray | None = None  # (frames, *LAYOUT_HW) uint8, if recorded


@dataclass
class Dataset:
    """Complete routes, plus the routes skipped as incomplete (counted, never silently)."""

    root: Path
    routes: list[Route]
    skipped_incomplete: list[str] = field(default_factory=list)

    @property
    def num_frames(self) -> int:
        return sum(len(r.frames) for r in self.routes)

    def summary(self) -> str:
        per_label = {c.value: sum(r.label is c for r in self.routes) for c in Command}
        return (
            f"{len(self.routes)} routes ({per_label}), {self.num_frames} frames, "
            f"{len(self.skipped_incomplete)} incomplete routes skipped"
        )


def read_image_rgb(path: str | Path) -> np.ndarray:
    """Read a JPEG as (H, W, 3) uint8 RGB; DatasetError naming the file if it is unreadable."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise DatasetError(f"missing or corrupt image {path}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _read_meta(path: Path) -> dict[str, Any]:
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"missing {path}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetError(f"corrupt {path}: {e}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        raise DatasetError(f"{path} is not a {FORMAT_NAME} file")
    if meta.get("version") != FORMAT_VERSION:
        raise DatasetError(f"{path}: unsupported version {meta.get('version')!r}")
    return meta


def _read_frames(route_dir: Path, expected: int) -> list[RouteFrame]:
    path = route_dir / "frames.csv"
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except FileNotFoundError:
        raise DatasetError(f"missing {path}") from None
    if not rows or tuple(rows[0]) != CSV_HEADER:
        raise DatasetError(f"{path}: header must be {','.join(CSV_HEADER)}")
    frames: list[RouteFrame] = []
    for line_no, row in enumerate(rows[1:], start=2):
        try:
            frame, t_ns, steering, throttle = int(row[0]), int(row[1]), float(row[2]), float(row[3])
        except (ValueError, IndexError):
            raise DatasetError(f"{path} line {line_no}: bad row {row!r}") from None
        if frame != len(frames):
            raise DatasetError(f"{path} line {line_no}: frame {frame}, expected {len(frames)}")
        if not (-1.0 <= steering <= 1.0 and 0.0 <= throttle <= 1.0):
            raise DatasetError(f"{path} line {line_no}: action out of range {row!r}")
        image_path = route_dir / "images" / image_name(frame)
        if not image_path.is_file():
            raise DatasetError(f"missing image {image_path} (named by {path} line {line_no})")
        frames.append(RouteFrame(image_path, t_ns, steering, throttle))
    if len(frames) != expected:
        raise DatasetError(f"{path} has {len(frames)} frames, route.json says {expected}")
    return frames


def _read_geometry(route_dir: Path, expected: int) -> np.ndarray | None:
    """geometry.csv as (frames, 4) float32, or None when the route has none."""
    path = route_dir / "geometry.csv"
    if not path.is_file():
        return None
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows or tuple(rows[0]) != GEOMETRY_HEADER:
        raise DatasetError(f"{path}: header must be {','.join(GEOMETRY_HEADER)}")
    values = np.empty((len(rows) - 1, len(GEOMETRY_FIELDS)), np.float32)
    for i, row in enumerate(rows[1:]):
        try:
            if int(row[0]) != i or len(row) != len(GEOMETRY_HEADER):
                raise ValueError
            values[i] = [float(v) for v in row[1:]]
        except (ValueError, IndexError):
            raise DatasetError(f"{path} line {i + 2}: bad row {row!r}") from None
    if len(values) != expected:
        raise DatasetError(f"{path} has {len(values)} rows, route.json says {expected} frames")
    if not np.isfinite(values).all():
        raise DatasetError(f"{path}: values must be finite")
    return values


def _check_layout(layout: np.ndarray, what: str) -> None:
    """ValueError unless `layout` is (..., *LAYOUT_HW) uint8 LAYOUT_CLASSES indices."""
    if layout.dtype != np.uint8 or layout.shape[-2:] != LAYOUT_HW:
        raise ValueError(f"{what} must be {LAYOUT_HW} uint8, got {layout.shape} {layout.dtype}")
    if layout.size and int(layout.max()) >= len(LAYOUT_CLASSES):
        raise ValueError(f"{what} holds a class >= {len(LAYOUT_CLASSES)}: {int(layout.max())}")


def _read_layout(route_dir: Path, expected: int) -> np.ndarray | None:
    """layout.npy as (frames, *LAYOUT_HW) uint8, or None when the route has none."""
    path = route_dir / "layout.npy"
    if not path.is_file():
        return None
    try:
        layout: np.ndarray = np.load(path, allow_pickle=False)
        _check_layout(layout, str(path))
    except (ValueError, OSError, EOFError) as e:
        raise DatasetError(f"corrupt {path}: {e}") from None
    if layout.ndim != 3 or len(layout) != expected:
        raise DatasetError(f"{path} has shape {layout.shape}, route.json says {expected} frames")
    return layout


def load_route(route_dir: str | Path) -> Route | None:
    """Read one route folder; None if it is incomplete (its writer did not close normally)."""
    route_dir = Path(route_dir)
    meta_path = route_dir / "route.json"
    meta = _read_meta(meta_path)
    if not meta.get("complete"):
        return None
    try:
        label = Command(meta["label"])
        frames = _read_frames(route_dir, int(meta["frames"]))
        return Route(
            id=str(meta["route_id"]),
            label=label,
            source=str(meta["source"]),
            camera_profile=str(meta["camera_profile"]),
            extra=dict(meta.get("extra") or {}),
            frames=frames,
            dir=route_dir,
            geometry=_read_geometry(route_dir, len(frames)),
            layout=_read_layout(route_dir, len(frames)),
        )
    except (KeyError, ValueError, TypeError) as e:
        raise DatasetError(f"{meta_path}: bad field {e}") from None


def load_dataset(root: str | Path) -> Dataset:
    """Read every route folder under `root` (sorted by id); incomplete ones are counted."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"dataset folder not found: {root}")
    dataset = Dataset(root=root, routes=[])
    for route_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        route = load_route(route_dir)
        if route is None:
            dataset.skipped_incomplete.append(route_dir.name)
        else:
            dataset.routes.append(route)
    return dataset
