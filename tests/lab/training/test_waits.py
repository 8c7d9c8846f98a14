"""The wait rounds: a policy drives a course through the car's loop, advised late by a real
oracle `codriver-server`, and only the frames the car waited on are written."""

from __future__ import annotations

from pathlib import Path

import pytest

from phone_side.car.dataset import load_dataset
from phone_side.cli import main
from phone_side.lab.sim.generate import write_scenes
from phone_side.lab.training.train import is_wait_route
from phone_side.lab.training.waits import collect_waits


def test_the_wait_for_the_first_answer_is_written_and_nothing_else(
    random_policy: Path, tmp_path: Path
) -> None:
    (course,) = write_scenes(tmp_path / "scenes", "one", "train", range(100, 101))
    out = tmp_path / "routes"
    summary = collect_waits(out, [str(course)], str(random_policy), 2.0, 5.0)
    assert summary.written >= 1 and summary.frames > 0
    routes = load_dataset(out).routes
    assert routes and all(is_wait_route(r) for r in routes)
    # a drive begins as a wait: the first run spans the first answer's 2 s, at 5 Hz
    first = next(r for r in routes if r.id == "slow000_train-one-100.00")
    assert 8 <= len(first.frames) <= 12, len(first.frames)
    assert first.extra["latency_s"] == 2.0 and first.extra["seed"] == 0
    assert first.geometry is not None and first.layout is not None  # the centre target's input
    assert first.frames[0].t_ns == 0  # from the drive's first frame
    again = collect_waits(out, [str(course)], str(random_policy), 2.0, 5.0)
    assert (again.skipped, again.written) == (1, 0)  # a course driven before is not driven again


def test_collect_wants_a_policy_for_its_wait_round(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["collect", "--scenario", "zigzag", "--out", str(tmp_path), "--wait-latency", "8"]
    assert main(argv) == 2
    assert "--wait-latency needs --policy" in capsys.readouterr().out
    assert not any(tmp_path.iterdir())  # nothing driven, nothing written
