"""Trial results appended as JSON lines the moment they finish, so a long suite that is
interrupted loses nothing and a rerun with the same output folder does only what is missing."""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
from pathlib import Path

from phone_side.car.policy.files import DEFAULT_MODEL_PATH
from phone_side.lab.evaluation.stats import TrialResult
from phone_side.lab.evaluation.suite import Batch
from phone_side.lab.sim.scenario import SCENARIO_DIR, scenario_path

# A key leaves a setting out only at the value it had when keys first left it out. When a
# default changes, its former value stays here, so trials run before never pass for the new one.
KEY_LEAVES_OUT: dict[str, object] = {"mirror": "off"}


def batch_key(batch: Batch) -> str:
    """Name, every setting not at its default, and what the scenario and policy files hold: a
    changed setting or an edited file is a different batch, never mixed in. A scenario file is
    named by its absolute path, however it was spelled."""
    settings = batch.settings
    named = settings.changed()
    values = settings.to_json()
    for name, former in KEY_LEAVES_OUT.items():
        named.pop(name, None)
        if values[name] != former:
            named[name] = values[name]
    scenario = scenario_path(settings.scenario)
    if scenario != SCENARIO_DIR / f"{settings.scenario}.json":  # a file, not a built-in name
        named["scenario"] = str(scenario.resolve())
    policy = settings.driving.policy
    policy_path = Path(policy) if policy is not None else DEFAULT_MODEL_PATH
    files = {"scenario": _digest(scenario), "policy": _digest(policy_path)}
    return batch.name + " " + json.dumps({**named, "files": files}, sort_keys=True)


def _digest(path: Path) -> str:
    stat = path.stat()
    return _digest_of(path.resolve(), stat.st_mtime_ns, stat.st_size)


@functools.cache
def _digest_of(path: Path, mtime_ns: int, size: int) -> str:
    """SHA-256 prefix of a file, computed once per version of it (mtime and size)."""
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


class Journal:
    def __init__(self, path: Path) -> None:
        self.path = path
        self._done: dict[str, dict[int, TrialResult]] = {}
        if path.exists():
            for number, line in enumerate(path.read_text().splitlines(), start=1):
                try:
                    entry = json.loads(line)
                    result = TrialResult(**{**entry["result"], "instruction_ages_s": tuple(
                        entry["result"]["instruction_ages_s"])})  # fmt: skip
                except (ValueError, KeyError, TypeError) as err:
                    raise ValueError(f"{path}:{number}: not a trial record ({err})") from None
                self._done.setdefault(entry["batch"], {})[result.seed] = result

    def done(self, batch: Batch) -> dict[int, TrialResult]:
        """Results already recorded for `batch`, by seed."""
        return dict(self._done.get(batch_key(batch), {}))

    def append(self, batch: Batch, result: TrialResult) -> None:
        record = {"batch": batch_key(batch), "result": dataclasses.asdict(result)}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a") as out:
            out.write(json.dumps(record) + "\n")
        self._done.setdefault(batch_key(batch), {})[result.seed] = result
