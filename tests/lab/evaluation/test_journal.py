from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from phone_side.lab.evaluation.journal import Journal, batch_key
from phone_side.lab.evaluation.settings import TrialSettings
from phone_side.lab.evaluation.stats import TrialResult
from phone_side.lab.evaluation.suite import Batch
from phone_side.lab.sim.scenario import SCENARIO_DIR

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


def test_an_edited_scenario_file_is_a_different_batch(tmp_path: Path) -> None:
    scene = tmp_path / "scene.json"
    scene.write_text((SCENARIO_DIR / "S010.json").read_text())
    batch = replace(BATCH, settings=replace(BATCH.settings, scenario=str(scene)))
    journal = Journal(tmp_path / "trials.jsonl")
    journal.append(batch, TrialResult(0, "success", "", 7.0, 210, 210))
    assert set(journal.done(batch)) == {0}
    scene.write_text(scene.read_text().replace('"x_m": 2.6', '"x_m": 2.9'))
    assert journal.done(batch) == {}


def test_keys_name_only_settings_off_their_defaults() -> None:
    # So a setting added later, at its default, keeps every journal written before it valid.
    settings = replace(BATCH.settings, latency_s=2.0)
    assert settings.changed() == {"scenario": "zigzag", "advisor": "server", "latency_s": 2.0}


def test_a_batch_is_keyed_by_its_flat_settings_off_their_defaults() -> None:
    """The key names each changed setting once, flat, as journals written before the car's
    settings were gathered into DriveSettings did; unchanged ones are left out."""
    settings = TrialSettings("zigzag", advisor="server", latency_s=2.0).drive(max_age_s=3.0)
    assert settings.changed() == {
        "scenario": "zigzag", "advisor": "server", "latency_s": 2.0, "max_age_s": 3.0,
    }  # fmt: skip
    assert "driving" not in settings.to_json() and settings.to_json()["inflight"] == 20


def test_a_scenario_file_is_one_batch_however_its_path_is_spelled(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "scenes").mkdir()
    (tmp_path / "scenes" / "s.json").write_text((SCENARIO_DIR / "S010.json").read_text())
    monkeypatch.chdir(tmp_path)
    relative, absolute = (
        replace(BATCH, settings=replace(BATCH.settings, scenario=spelled))
        for spelled in ("scenes/s.json", str(tmp_path / "scenes" / "s.json"))
    )
    journal = Journal(tmp_path / "trials.jsonl")
    journal.append(absolute, TrialResult(0, "success", "", 7.0, 210, 210))
    assert set(journal.done(relative)) == {0}


def test_a_changed_default_never_passes_for_the_trials_run_before_it(tmp_path: Path) -> None:
    journal = Journal(tmp_path / "trials.jsonl")
    before = replace(BATCH, settings=BATCH.settings.drive(mirror="off"))  # the former default
    journal.append(before, TrialResult(0, "success", "", 7.0, 210, 210))
    assert "mirror" not in batch_key(before)  # so journals written before the change resume
    assert journal.done(BATCH) == {}  # the default now (--mirror decision) is another batch
    assert '"mirror": "decision"' in batch_key(BATCH)
