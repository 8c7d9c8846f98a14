"""The suites: the paper's matrix and the tuning variants, built from the CLI's arguments."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from phone_side.cli import build_parser
from phone_side.lab.evaluation.suite import paper_suite, tuned, tuning_suite


def _args(*argv: str) -> argparse.Namespace:
    return build_parser().parse_args(["eval", *argv])


def test_the_paper_suite_is_the_papers_matrix_plus_the_latency_sweep() -> None:
    batches = paper_suite(_args("--suite", "paper"))
    assert len(batches) == 7 * 3 + 2 * 6 + 4 + 3
    assert all(len(b.seeds) == 30 for b in batches)
    zigzag = {b.name: b for b in batches if b.settings.scenario == "zigzag"}
    assert zigzag["zigzag none"].settings.advisor == "none"
    late = zigzag["zigzag oracle latency 8s"].settings
    assert (late.latency_s, late.driving.max_age_s, late.advisor) == (8.0, 9.0, "server")
    # Each started advisor answers under its own prefix, so two backends never both answer.
    assert late.key_prefix == "eval/oracle"
    assert zigzag["zigzag vision"].settings.key_prefix == "eval/vision"
    # The tuned sweep: the whole latency covered by frames in flight, at most 20 of them.
    for latency_s, hz, inflight, scale in ((1.0, 10.0, 10, 0.5), (2.0, 10.0, 20, 0.5),
                                           (8.0, 2.5, 20, 0.125)):  # fmt: skip
        setting = zigzag[f"zigzag oracle tuned latency {latency_s:g}s"].settings
        assert (setting.driving.advise_hz, setting.driving.inflight) == (hz, inflight)
        assert setting.driving.fallback_throttle_scale == scale
        assert setting.driving.max_age_s == latency_s + 1.0
    assert zigzag["zigzag oracle errors 0.3"].settings.error_rate == 0.3
    with pytest.raises(ValueError, match="latency > 0"):
        tuned(late, 0.0)


def test_the_tuning_suite_varies_one_thing_at_a_time_against_the_naive_setting() -> None:
    suite = {
        b.name.rsplit("2s ", 1)[1]: b.settings for b in tuning_suite(_args("--suite", "tuning"))
    }
    car = {label: settings.driving for label, settings in suite.items()}
    assert suite["naive"].latency_s == 2.0
    assert (car["naive"].inflight, car["naive"].fallback_throttle_scale) == (1, 1.0)
    assert car["inflight 4"].inflight == 4 and car["inflight 4"].max_age_s == car["naive"].max_age_s
    assert car["slow-down 0.5"].fallback_throttle_scale == 0.5
    # A full pipeline keeps one frame per period in flight over the whole latency.
    assert car["inflight 20"].inflight == 20
    assert car["speed cap 0.5"].max_throttle == 0.5
    assert car["inflight 20 + speed cap 0.75"].max_throttle == 0.75
    assert all(s.scenario == "zigzag" and s.advisor == "server" for s in suite.values())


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
