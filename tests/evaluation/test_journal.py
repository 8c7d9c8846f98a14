from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from phone_side.evaluation.journal import Journal
from phone_side.evaluation.stats import TrialResult
from phone_side.evaluation.suite import Batch
from phone_side.evaluation.trial import TrialSettings

BATCH = Batch("zigzag oracle", TrialSettings("zigzag", advisor="server"), (0, 1, 2), "oracle")


def test_results_survive_a_restart_and_settings_never_mix(tmp_path: Path) -> None:
    path = tmp_path / "trials.jsonl"
    first = Journal(path)
    result = TrialResult(1, "collision", "bin#4", 7.1, 213, 200, (0.1, 0.13))
    first.append(BATCH, result)
    again = Journal(path)
    assert again.done(BATCH) == {1: result}
    other = replace(BATCH, settings=replace(BATCH.settings, latency_s=1.0))
    assert again.done(other) == {}


def test_a_damaged_journal_names_its_line(tmp_path: Path) -> None:
    path = tmp_path / "trials.jsonl"
    Journal(path).append(BATCH, TrialResult(0, "success", "", 18.0, 540, 540))
    with path.open("a") as out:
        out.write('{"batch": "x", "result": {"seed": 1}}\n')
    with pytest.raises(ValueError, match=r"trials\.jsonl:2"):
        Journal(path)
