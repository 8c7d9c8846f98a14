from __future__ import annotations

from dataclasses import replace

import pytest

from phone_side.lab.evaluation.stats import TrialResult, summarize, wilson_interval


def test_wilson_interval_matches_hand_computed_values() -> None:
    # 12 of 30: p = 0.4; Wilson 95 % interval (0.2459, 0.5768), computed by hand.
    low, high = wilson_interval(12, 30)
    assert low == pytest.approx(0.2459, abs=1e-4)
    assert high == pytest.approx(0.5768, abs=1e-4)
    low, high = wilson_interval(30, 30)
    assert high == 1.0 and low == pytest.approx(0.8865, abs=1e-4)
    assert wilson_interval(0, 30)[0] == 0.0
    for successes in range(31):  # the rate always lies inside its interval
        low, high = wilson_interval(successes, 30)
        assert low <= successes / 30 <= high
    with pytest.raises(ValueError):
        wilson_interval(3, 0)


def test_summary_counts_causes_times_and_advice() -> None:
    results = [
        TrialResult(0, "success", "", 10.0, 300, 300, (0.1, 0.2)),
        TrialResult(1, "success", "", 12.0, 360, 180, (0.3,)),
        TrialResult(2, "collision", "cone_large#2", 4.0, 120, 0),
        TrialResult(3, "collision", "cone_large#5", 5.0, 150, 30, (1.0,)),
        TrialResult(4, "timeout", "", 60.0, 1800, 0),
    ]
    summary = summarize(results)
    assert summary.successes == 2 and summary.success_rate == 0.4
    assert summary.outcomes == {"collision:cone_large": 2, "success": 2, "timeout": 1}
    assert summary.mean_time_s == 11.0
    assert summary.advised_share == pytest.approx(510 / 2730)
    assert summary.age_s == {"p50": 0.2, "p90": 1.0, "max": 1.0}
    assert summary.to_json()["ci95"] == list(summary.ci95)
    assert summary.frames_per_s is None, "a trial that kept no frame count gives no load"


def test_summary_gives_the_load_on_the_advisor_per_second_driven() -> None:
    results = [
        TrialResult(0, "success", "", 10.0, 300, 300, frames_sent=100),
        TrialResult(1, "collision", "bin#1", 5.0, 150, 150, frames_sent=20),
    ]
    assert summarize(results).frames_per_s == pytest.approx(120 / 15.0)
    assert summarize(results).answered_share is None, "no answer count kept: none given"
    answered = [replace(results[0], frames_answered=30), replace(results[1], frames_answered=6)]
    assert summarize(answered).answered_share == pytest.approx(36 / 120)
