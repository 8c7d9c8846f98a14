from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from phone_side.car.dataset import (
    GEOMETRY_FIELDS,
    LAYOUT_CLASSES,
    LAYOUT_HW,
    DatasetError,
    RouteWriter,
    load_dataset,
    read_image_rgb,
)
from shared import Command
from tests.policy_fixtures import write_synthetic_dataset


def _write(root: Path, route_id: str = "r0", frames: int = 3, **kw: Any) -> None:
    kw = {"label": Command.LEFT, "source": "test", "camera_profile": "sim", **kw}
    with RouteWriter(root, route_id, **kw) as w:
        for t in range(frames):
            w.add(np.full((160, 320, 3), 10 * t, np.uint8), 100 + t, -0.25 * t, 0.5)


def test_round_trip(tmp_path: Path) -> None:
    _write(tmp_path, extra={"scenario": "S010", "seed": 3})
    ds = load_dataset(tmp_path)
    assert ds.skipped_incomplete == []
    (route,) = ds.routes
    assert (route.id, route.label, route.source, route.camera_profile) == (
        "r0",
        Command.LEFT,
        "test",
        "sim",
    )
    assert route.extra == {"scenario": "S010", "seed": 3}
    assert [f.t_ns for f in route.frames] == [100, 101, 102]
    assert [f.steering for f in route.frames] == [0.0, -0.25, -0.5]
    image = read_image_rgb(route.frames[2].image_path)
    assert image.shape == (160, 320, 3) and abs(int(image.mean()) - 20) <= 2


def test_colour_order_is_rgb(tmp_path: Path) -> None:
    with RouteWriter(tmp_path, "red", label=Command.MIDDLE, source="t", camera_profile="sim") as w:
        image = np.zeros((16, 16, 3), np.uint8)
        image[..., 0] = 255
        w.add(image, 1, 0.0, 0.0)
    back = read_image_rgb(load_dataset(tmp_path).routes[0].frames[0].image_path)
    assert back[..., 0].mean() > 240 and back[..., 2].mean() < 15


def test_interrupted_route_is_counted_not_loaded(tmp_path: Path) -> None:
    _write(tmp_path, "good")
    with (
        pytest.raises(KeyboardInterrupt),
        RouteWriter(tmp_path, "cut", label=Command.RIGHT, source="t", camera_profile="sim") as w,
    ):
        w.add(np.zeros((8, 8, 3), np.uint8), 1, 0.0, 0.0)
        raise KeyboardInterrupt
    ds = load_dataset(tmp_path)
    assert [r.id for r in ds.routes] == ["good"]
    assert ds.skipped_incomplete == ["cut"]
    assert "1 incomplete" in ds.summary()
    # the rows written before the interruption are on disk
    assert (tmp_path / "cut" / "frames.csv").read_text().count("\n") == 2


def test_refuses_to_overwrite(tmp_path: Path) -> None:
    _write(tmp_path)
    with pytest.raises(FileExistsError):
        _write(tmp_path)


@pytest.mark.parametrize(
    ("image", "t_ns", "steering", "throttle"),
    [
        (np.zeros((8, 8), np.uint8), 5, 0.0, 0.0),
        (np.zeros((8, 8, 3), np.float32), 5, 0.0, 0.0),
        (np.zeros((8, 8, 3), np.uint8), 1, 0.0, 0.0),  # not after the first frame's t_ns=1
        (np.zeros((8, 8, 3), np.uint8), 5, 1.5, 0.0),
        (np.zeros((8, 8, 3), np.uint8), 5, 0.0, -0.1),
        (np.zeros((8, 8, 3), np.uint8), 5, float("nan"), 0.0),
    ],
)
def test_add_validates(
    tmp_path: Path, image: np.ndarray, t_ns: int, steering: float, throttle: float
) -> None:
    with RouteWriter(tmp_path, "r", label=Command.LEFT, source="t", camera_profile="sim") as w:
        w.add(np.zeros((8, 8, 3), np.uint8), 1, 0.0, 0.0)
        with pytest.raises(ValueError):
            w.add(image, t_ns, steering, throttle)


def test_bad_route_id(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        RouteWriter(tmp_path, "../evil", label=Command.LEFT, source="t", camera_profile="sim")


def _corrupt(root: Path, what: str) -> Path:
    route = root / "r000"
    if what == "route.json":
        (route / "route.json").write_text("{not json")
        return route / "route.json"
    if what == "no route.json":
        (route / "route.json").unlink()
        return route / "route.json"
    if what == "frames.csv row":
        with open(route / "frames.csv", "a") as f:
            f.write("5,oops,0,0\n")
        return route / "frames.csv"
    if what == "missing image":
        (route / "images" / "000002.jpg").unlink()
        return route / "images" / "000002.jpg"
    if what == "row count":
        meta = json.loads((route / "route.json").read_text())
        meta["frames"] = 99
        (route / "route.json").write_text(json.dumps(meta))
        return route / "frames.csv"
    raise AssertionError(what)


@pytest.mark.parametrize(
    "what", ["route.json", "no route.json", "frames.csv row", "missing image", "row count"]
)
def test_corruption_names_the_file(tmp_path: Path, what: str) -> None:
    write_synthetic_dataset(tmp_path, routes=2, frames=3)
    bad = _corrupt(tmp_path, what)
    with pytest.raises(DatasetError, match=str(bad)):
        load_dataset(tmp_path)


def test_corrupt_jpeg_names_the_file(tmp_path: Path) -> None:
    write_synthetic_dataset(tmp_path, routes=1, frames=2)
    image = tmp_path / "r000" / "images" / "000001.jpg"
    image.write_bytes(b"not a jpeg")
    with pytest.raises(DatasetError, match=str(image)):
        read_image_rgb(load_dataset(tmp_path).routes[0].frames[1].image_path)


def test_geometry_round_trip_and_absence(tmp_path: Path) -> None:
    write_synthetic_dataset(tmp_path / "sim", routes=2, frames=3, geometry=True)
    write_synthetic_dataset(tmp_path / "car", routes=1, frames=3)
    route = load_dataset(tmp_path / "sim").routes[1]
    assert route.geometry is not None and route.geometry.shape == (3, len(GEOMETRY_FIELDS))
    assert route.geometry[:, 2].tolist() == [4.0, 3.0, 2.0]  # distance ahead, as written
    assert load_dataset(tmp_path / "car").routes[0].geometry is None


def test_geometry_for_every_frame_or_none(tmp_path: Path) -> None:
    image = np.zeros((16, 32, 3), np.uint8)
    with RouteWriter(tmp_path, "r0", label=Command.LEFT, source="t", camera_profile="sim") as w:
        w.add(image, 1, 0.0, 0.5, (0.0, 0.0, 4.0, 0.0))
        with pytest.raises(ValueError, match="every frame"):
            w.add(image, 2, 0.0, 0.5)
        with pytest.raises(ValueError, match="finite"):
            w.add(image, 3, 0.0, 0.5, (0.0, float("nan"), 4.0, 0.0))
    with RouteWriter(tmp_path, "r1", label=Command.LEFT, source="t", camera_profile="sim") as w:
        w.add(image, 1, 0.0, 0.5)
        with pytest.raises(ValueError, match="every frame"):
            w.add(image, 2, 0.0, 0.5, (0.0, 0.0, 4.0, 0.0))


def test_layout_round_trip_and_checks(tmp_path: Path) -> None:
    write_synthetic_dataset(tmp_path / "sim", routes=2, frames=3, layout=True)
    route = load_dataset(tmp_path / "sim").routes[1]
    assert route.layout is not None and route.layout.shape == (3, *LAYOUT_HW)
    assert route.layout.dtype == np.uint8 and set(np.unique(route.layout)) == {0, 1, 2}
    assert load_dataset(tmp_path / "sim").routes[0].geometry is None  # each is optional
    image, cells = np.zeros((16, 32, 3), np.uint8), np.zeros(LAYOUT_HW, np.uint8)
    with RouteWriter(tmp_path, "r0", label=Command.LEFT, source="t", camera_profile="sim") as w:
        w.add(image, 1, 0.0, 0.5, layout=cells)
        with pytest.raises(ValueError, match="every frame"):
            w.add(image, 2, 0.0, 0.5)
        with pytest.raises(ValueError, match="uint8"):
            w.add(image, 3, 0.0, 0.5, layout=np.zeros((10, 20), np.uint8))
        with pytest.raises(ValueError, match="class"):
            w.add(image, 4, 0.0, 0.5, layout=cells + len(LAYOUT_CLASSES))


@pytest.mark.parametrize("damage", ["garbage", "frames", "class"])
def test_corrupt_layout_names_the_file(tmp_path: Path, damage: str) -> None:
    write_synthetic_dataset(tmp_path, routes=1, frames=3, layout=True)
    path = tmp_path / "r000" / "layout.npy"
    if damage == "garbage":
        path.write_bytes(b"not an array")
    else:
        layout = np.load(path)
        np.save(path, layout[:2] if damage == "frames" else layout + 3)
    with pytest.raises(DatasetError, match=str(path)):
        load_dataset(tmp_path)


@pytest.mark.parametrize("damage", ["bad row", "short", "header"])
def test_corrupt_geometry_names_the_file(tmp_path: Path, damage: str) -> None:
    write_synthetic_dataset(tmp_path, routes=1, frames=3, geometry=True)
    path = tmp_path / "r000" / "geometry.csv"
    lines = path.read_text().splitlines()
    if damage == "bad row":
        lines[2] = "1,0.1,oops,3,0"
    elif damage == "short":
        lines = lines[:-1]
    else:
        lines[0] = "frame,x,y"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError, match=str(path)):
        load_dataset(tmp_path)


def test_missing_root(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="not found"):
        load_dataset(tmp_path / "nope")
