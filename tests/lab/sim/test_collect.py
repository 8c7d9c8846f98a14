"""Collection: routes in the dataset format, clean labels, resumable after an interruption."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

from phone_side.car.dataset import LAYOUT_HW, load_dataset
from phone_side.lab.sim.collect import collect, plan_routes
from shared import Command


def test_route_plan_cycles_sides_and_scenarios() -> None:
    plans = plan_routes(["S010", "empty"], 6, seed=10)
    assert [p.side for p in plans] == [Command.LEFT, Command.RIGHT, Command.MIDDLE] * 2
    assert [p.seed for p in plans] == list(range(10, 16))
    assert plans[0].route_id == "0000_S010_left"


def test_collect_writes_routes_and_resumes(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    summary = collect(out, ["S010", "empty"], 3, width=32, height=16, progress=False)
    assert summary.written == 3 and not summary.failed
    dataset = load_dataset(out)
    assert sorted(r.label for r in dataset.routes) == sorted(
        [Command.LEFT, Command.RIGHT, Command.MIDDLE]
    )
    left = next(r for r in dataset.routes if r.label is Command.LEFT)
    assert left.source == "sim" and left.camera_profile == "sim"
    assert left.extra["scenario"] == "S010" and len(left.frames) > 60
    assert min(f.steering for f in left.frames) < -0.3  # the clean command swerves left
    # the car's place in the scene, frame by frame: it swerves out left, the group comes nearer
    assert left.geometry is not None and len(left.geometry) == len(left.frames)
    offset, _, ahead, _ = left.geometry.T
    assert offset.max() > 0.3 and ahead[0] > ahead[len(ahead) // 3]
    assert left.layout is not None and left.layout.shape == (len(left.frames), *LAYOUT_HW)

    # an interrupted route (writer never closed) is redone; complete ones are skipped
    meta_path = out / "0001_S010_right" / "route.json"
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({**meta, "complete": False}))
    again = collect(out, ["S010", "empty"], 4, width=32, height=16, progress=False)
    assert (again.skipped, again.written) == (2, 2)
    assert len(load_dataset(out).routes) == 4


def test_a_course_is_one_route_per_run_of_equal_label(tmp_path: Path) -> None:
    (plan,) = plan_routes(["zigzag"], 1, seed=0, courses=True)
    assert plan.side is None and plan.route_id == "0000_zigzag_course"
    out = tmp_path / "ds"
    summary = collect(out, ["zigzag"], 1, width=32, height=16, progress=False, courses=True)
    assert summary.written == 1 and not summary.failed
    routes = sorted(load_dataset(out).routes, key=lambda r: r.id)
    assert [r.id for r in routes] == [f"0000_zigzag_course.{k:02d}" for k in range(len(routes))]
    labels = [r.label for r in routes]
    assert {Command.LEFT, Command.RIGHT} <= set(labels)  # the zigzag's groups go both ways
    assert all(a is not b for a, b in itertools.pairwise(labels))  # a new route at each change
    assert sum(len(r.frames) for r in routes) == summary.frames
    assert {r.extra["side"] for r in routes} == {"course"}
    again = collect(out, ["zigzag"], 1, width=32, height=16, progress=False, courses=True)
    assert (again.skipped, again.written) == (1, 0)
