"""Trial results appended as JSON lines the moment they finish, so a long suite that is
interrupted loses nothing and a rerun with the same output folder does only what is missing."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from phone_side.evaluation.stats import TrialResult
from phone_side.evaluation.suite import Batch


def batch_key(batch: Batch) -> str:
    """Name and every setting: a changed setting is a different batch, never mixed in."""
    return batch.name + " " + json.dumps(batch.settings.to_json(), sort_keys=True)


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
