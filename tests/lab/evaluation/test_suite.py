"""The suites: the paper's matrix, the tuning splits and the generalization scenes, built from
the CLI's arguments."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from phone_side.car.settings import DriveSettings
from phone_side.cli import build_parser
from phone_side.lab.evaluation.suite import (
    FIRST_COMMAND_CANDIDATES,
    NEXT_DECISION_CANDIDATES,
    NEXT_DECISION_VAL_SCENARIO,
    VAL_SCENARIOS,
    paper_suite,
    tuning_suite,
)


def _args(*argv: str) -> argparse.Namespace:
    return build_parser().parse_args(["eval", *argv])


def test_the_paper_suite_is_the_papers_matrix_plus_the_latency_sweep() -> None:
    batches = paper_suite(_args("--suite", "paper"))
    assert len(batches) == 7 * 3 + 2 * 6 + 3
    assert all(len(b.seeds) == 30 for b in batches)
    zigzag = {b.name: b for b in batches if b.settings.scenario == "zigzag"}
    assert zigzag["zigzag none"].settings.advisor == "none"
    late = zigzag["zigzag oracle latency 8s"].settings
    assert (late.latency_s, late.driving.max_age_s, late.advisor) == (8.0, 12.0, "server")
    assert late.driving.inflight == 20, "the sweep drives with the car's defaults"
    # Each started advisor answers under its own prefix, so two backends never both answer.
    assert late.key_prefix == "eval/oracle"
    assert zigzag["zigzag vision"].settings.key_prefix == "eval/vision"
    assert zigzag["zigzag oracle errors 0.3"].settings.error_rate == 0.3


def test_the_tuning_suite_chooses_on_val_and_reports_on_test_apart() -> None:
    oracle = ("--suite", "tuning", "--backend", "oracle", "--trials", "5")
    val = tuning_suite(_args(*oracle, "--split", "val"))
    test = tuning_suite(_args(*oracle))
    assert {b.settings.scenario for b in val} == {*VAL_SCENARIOS, NEXT_DECISION_VAL_SCENARIO}
    assert {b.settings.scenario for b in test} == {"zigzag"}
    assert not {s for b in val for s in b.seeds} & {s for b in test for s in b.seeds}
    waits = [b for b in val if "wait" in b.name]
    assert {b.settings.driving.wait_throttle_scale for b in waits} == {0.25, 0.5}
    assert all(b.settings.latency_s == 8.0 for b in waits)
    middles = [b.settings for b in val if "middle-ahead" in b.name]
    assert {s.driving.middle_ahead for s in middles} == {"keep-side", "follow"}
    assert all((s.latency_s, s.error_rate, s.error_run_s) == (0, 0.2, 1.0) for s in middles)
    nexts = [b.settings for b in val if "next-decision" in b.name]
    candidates = {(s.driving.next_decision, s.driving.next_agreement) for s in nexts}
    assert candidates == set(NEXT_DECISION_CANDIDATES)
    assert {(s.latency_s, s.error_rate) for s in nexts} == {(8.0, 0.2), (8.0, 0.0)}
    firsts = [b.settings for b in val if "first-command" in b.name]
    assert {(s.driving.first_command, s.latency_s) for s in firsts} == {
        (first, latency) for first in FIRST_COMMAND_CANDIDATES for latency in (0.0, 8.0)
    } - {("vote", 8.0)}, "the default at 8 s is the next-decision rows' (use, 0.5)"
    defaults = DriveSettings()
    assert (defaults.next_decision, defaults.next_agreement, defaults.first_command, 0.2) in {
        (s.driving.next_decision, s.driving.next_agreement, s.driving.first_command, s.error_rate)
        for s in nexts
    }
    assert all((s.error_rate, s.error_run_s) == (0.2, 1.0) for s in firsts)
    by_name = {b.name.removeprefix("zigzag oracle "): b.settings for b in test}
    assert [by_name[f"latency {s}s"].latency_s for s in (0, 2, 4, 8)] == [0, 2, 4, 8]
    assert by_name["latency 4s p90 8s"].latency_p90_s == 8.0
    runs = by_name["latency 8s errors 0.2 in 1s runs"]
    assert (runs.error_rate, runs.error_run_s, runs.latency_s) == (0.2, 1.0, 8.0)
    assert all(s.driving == by_name["latency 0s"].driving for s in by_name.values())


def test_the_generalization_suite_runs_every_scene_once_per_advisor(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from phone_side.lab.evaluation import suite

    monkeypatch.setattr(suite, "GENERALIZATION_SCENES", (("one", 2), ("dim", 1)))
    args = _args("--suite", "generalization", "--out", str(tmp_path), "--split", "val")
    batches = suite.generalization_suite(args)
    names = [b.name for b in batches]
    assert names[:3] == ["val-one-000 none", "val-one-000 vision", "val-one-000 oracle"]
    assert len(batches) == 9 and all(b.seeds == (0,) for b in batches)
    assert sorted(p.name for p in (tmp_path / "scenes").iterdir()) == [
        "val-dim-000.json", "val-one-000.json", "val-one-001.json",
    ]  # fmt: skip
    with pytest.raises(ValueError, match="needs --out"):
        suite.generalization_suite(_args("--suite", "generalization"))


def test_the_generalization_suite_drives_only_the_advisors_asked_for(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from phone_side.lab.evaluation import suite

    monkeypatch.setattr(suite, "GENERALIZATION_SCENES", (("one", 2),))
    argv = ("--suite", "generalization", "--out", str(tmp_path))
    oracle = suite.generalization_suite(_args(*argv, "--advisors", "oracle"))
    assert [b.name for b in oracle] == ["test-one-000 oracle", "test-one-001 oracle"]
    assert all(b.settings.advisor == "server" for b in oracle)
    two = suite.generalization_suite(_args(*argv, "--advisors", "none,openai"))
    assert [(b.backend, b.settings.advisor) for b in two][:2] == [
        (None, "none"),
        ("openai", "server"),
    ]
    for wrong in ("oracle,oracle", "vision,gpt"):
        with pytest.raises(SystemExit):
            _args(*argv, "--advisors", wrong)


def test_another_scene_set_draws_other_scenes_of_the_same_families(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from phone_side.lab.evaluation import suite

    monkeypatch.setattr(suite, "GENERALIZATION_SCENES", (("one", 2), ("dim", 1)))
    argv = ("--suite", "generalization", "--split", "val", "--scene-set", "1")
    batches = suite.generalization_suite(_args(*argv, "--out", str(tmp_path / "set1")))
    assert [b.name for b in batches][::3] == [
        "val-one-002 none", "val-one-003 none", "val-dim-001 none",
    ]  # fmt: skip
    set0 = suite.generalization_suite(_args(*argv[:-1], "0", "--out", str(tmp_path / "set0")))
    assert not {b.settings.scenario.rsplit("/")[-1] for b in batches} & {
        b.settings.scenario.rsplit("/")[-1] for b in set0
    }, "two sets share no scene"
    with pytest.raises(SystemExit):
        _args(*argv[:-1], "-1")
