"""plot-latency: eval runs at several latencies pooled into one picture, per split and latency."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from phone_side.cli import build_parser
from phone_side.lab.evaluation.latency_plot import pooled_points
from phone_side.lab.evaluation.stats import TrialResult, summarize

WIN = TrialResult(0, "success", "", 20.0, 600, 500, (2.1,))
SLOW_WIN = TrialResult(0, "success", "", 30.0, 900, 500, (2.1,))
LOSS = TrialResult(0, "collision", "chair#0", 9.0, 270, 100, (2.5,))


def _run(
    folder: Path, latency_s: float, results: dict[str, TrialResult], p90: float | None = None
) -> Path:
    """An eval --out folder as the generalization suite writes it: a batch per scene."""
    batches = []
    for scene, result in results.items():
        for backend in ("oracle", "vision"):
            settings = {"scenario": f"{folder}/scenes/{scene}.json", "latency_s": latency_s,
                        "latency_p90_s": p90}  # fmt: skip
            batches.append({"name": f"{scene} {backend}", "backend": backend,
                            "settings": settings, **summarize([result]).to_json()})  # fmt: skip
    folder.mkdir(parents=True)
    (folder / "results.json").write_text(json.dumps({"batches": batches}))
    return folder


def test_runs_of_one_split_at_one_latency_pool_into_one_point(tmp_path: Path) -> None:
    runs = [
        _run(tmp_path / "set0", 8.0, {"val-one-000": WIN, "val-two-000": LOSS}),
        _run(tmp_path / "set1", 8.0, {"val-one-006": SLOW_WIN}),
        _run(tmp_path / "instant", 0.0, {"val-one-000": WIN, "val-two-000": WIN}),
        _run(tmp_path / "lognormal", 4.0, {"test-one-000": WIN}, p90=8.0),
    ]
    points = {(series, latency): s for series, latency, s in pooled_points(runs, "oracle")}
    assert sorted(points) == [
        ("test oracle, lognormal to p90 8 s", 4.0), ("val oracle", 0.0), ("val oracle", 8.0),
    ]  # fmt: skip
    late = points[("val oracle", 8.0)]
    assert (late.successes, late.trials, late.mean_time_s) == (2, 3, 25.0)
    assert late.outcomes == {"collision:chair": 1, "success": 2}
    assert late.ci95[0] < 2 / 3 < late.ci95[1]


def test_the_command_writes_the_picture_and_names_a_bad_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    runs = [_run(tmp_path / f"l{s:g}", s, {"test-one-000": WIN}) for s in (0.0, 8.0)]
    out = tmp_path / "latency.png"
    args = build_parser().parse_args(["plot-latency", *map(str, runs), "--out", str(out)])
    assert args.func(args) == 0
    assert out.read_bytes()[:4] == b"\x89PNG"
    assert "test oracle at 8 s: 1/1, 20.0 s" in capsys.readouterr().out
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "results.json").write_text("{not json")
    for bad, why in ((tmp_path / "broken", "not an eval's results"),
                     (tmp_path / "missing", "not an eval's results")):  # fmt: skip
        args = build_parser().parse_args(["plot-latency", str(bad), "--out", str(out)])
        assert args.func(args) == 2
        assert why in capsys.readouterr().out
    args = build_parser().parse_args(
        ["plot-latency", str(runs[0]), "--backend", "openai", "--out", str(out)]
    )
    assert args.func(args) == 2
    assert "no batch with the openai advisor" in capsys.readouterr().out
