"""`eval --rerun DIR`: each trial is a recording of its own, named after its batch and seed,
with the scenario's map under the path."""

from __future__ import annotations

import json
from pathlib import Path

from phone_side.car import rerun_view as rv
from phone_side.car.settings import DriveSettings
from phone_side.lab.evaluation.runner import run_batches, trial_recording
from phone_side.lab.evaluation.settings import TrialSettings
from phone_side.lab.sim.scenario import SCENARIO_DIR
from tests.car.test_rerun_view import rows


def test_each_trial_is_an_rrd_of_its_own(random_policy: Path, tmp_path: Path) -> None:
    short = json.loads((SCENARIO_DIR / "S010.json").read_text()) | {"timeout_s": 0.4}
    scenario = tmp_path / "S010-short.json"  # a trial of 42 ticks at most
    scenario.write_text(json.dumps(short))
    settings = TrialSettings(
        scenario=str(scenario), advisor="none", driving=DriveSettings(policy=str(random_policy))
    )
    out = tmp_path / "rerun"
    out.mkdir()
    ((first, second),) = run_batches(
        [(settings, (0, 1))], session=None, workers=1, names=["S010 none"], rerun=str(out)
    )
    assert sorted(p.name for p in out.iterdir()) == ["S010-none-seed-0.rrd", "S010-none-seed-1.rrd"]
    for result in (first, second):
        timed, static = rows(out / f"S010-none-seed-{result.seed}.rrd")
        # Every tick, whole (the trial waited for its view); a frame each tick in the simulator.
        assert timed[rv.STEERING] == timed[rv.CAMERA] == result.ticks > 0
        assert timed[rv.PATH] == result.ticks - 1
        assert static[rv.SCENE] == 1


def test_a_url_takes_every_trial() -> None:
    url = "rerun+http://127.0.0.1:9876/proxy"
    assert trial_recording(url, "zigzag oracle seed 3") == url
    assert trial_recording("runs/rr", "zigzag oracle, latency 2s seed 3") == str(
        Path("runs/rr/zigzag-oracle-latency-2s-seed-3.rrd")
    )
