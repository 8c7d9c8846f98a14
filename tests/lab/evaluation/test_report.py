"""The suite outputs: the table and the plot each kind of suite gets."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from phone_side.lab.evaluation.report import _series, write_suite_outputs
from phone_side.lab.evaluation.settings import TrialSettings
from phone_side.lab.evaluation.stats import TrialResult, summarize
from phone_side.lab.evaluation.suite import Batch

ZIGZAG = TrialSettings("zigzag", advisor="server", latency_s=2.0)
WIN = TrialResult(0, "success", "", 20.0, 600, 500, (2.1,))
LOSS = TrialResult(1, "collision", "bin#4", 9.0, 270, 100, (2.5,))


def _write(out: Path, batches: list[Batch]) -> set[str]:
    summaries = [summarize([WIN, LOSS][: 1 + i % 2]) for i in range(len(batches))]
    write_suite_outputs(out, batches, summaries, {"batches": []})
    return {path.name for path in out.iterdir()}


def test_settings_at_one_latency_get_a_bar_per_setting(tmp_path: Path) -> None:
    batches = [
        Batch(f"zigzag oracle latency 2s {label}", ZIGZAG.drive(inflight=n), (0, 1), "oracle")
        for n, label in ((1, "naive"), (8, "inflight 8"), (20, "inflight 20"))
    ]
    assert _write(tmp_path, batches) == {"results.json", "results.md", "settings.png"}
    table = (tmp_path / "results.md").read_text()
    assert "| zigzag oracle latency 2s inflight 8 | 1/2 (50%) |" in table


def test_a_latency_sweep_gets_success_against_latency(tmp_path: Path) -> None:
    batches = [
        Batch(f"zigzag {b} latency {s:g}s", replace(ZIGZAG, latency_s=s), (0,), b)
        for b in ("oracle", "vision")
        for s in (0.0, 2.0)
    ]
    assert "latency.png" in _write(tmp_path, batches)
    # One line per advisor and setting, whatever its latency.
    names = {_series(b) for b in batches}
    tuned = Batch("zigzag oracle tuned latency 4s", replace(ZIGZAG, latency_s=4.0), (0,), "oracle")
    assert names | {_series(tuned)} == {"oracle", "vision", "oracle tuned"}


def test_family_table_counts_generated_scenes_per_family_and_advisor() -> None:
    from phone_side.lab.evaluation.report import family_table

    def pair(name: str, successes: int) -> tuple[Any, Any]:
        batch = SimpleNamespace(name=name)
        return batch, SimpleNamespace(successes=successes, trials=1)

    table = family_table(
        [pair("test-one-000 none", 0), pair("test-one-000 oracle", 1),
         pair("test-dim-000 none", 1), pair("test-dim-000 oracle", 1), pair("zigzag oracle", 1)]
    )  # fmt: skip
    assert table.splitlines()[0] == "| family | none | oracle |"
    assert "| one | 0/1 | 1/1 |" in table and table.splitlines()[-1] == "| all | 1/2 | 2/2 |"
    assert family_table([pair("zigzag oracle", 1)]) == ""
