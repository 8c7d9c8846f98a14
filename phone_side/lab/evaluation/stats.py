"""Summary statistics of a batch of trials: success rate with a Wilson interval, causes, ages."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any

Z_95 = 1.959963984540054  # two-sided 95 % normal quantile


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion; honest at 0 % and 100 %, unlike the
    normal approximation, which matters with 30 trials."""
    if trials <= 0:
        raise ValueError("trials must be > 0")
    if not 0 <= successes <= trials:
        raise ValueError("successes must be in 0..trials")
    p = successes / trials
    denominator = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    # Exactly 0 (1) at 0 (all) successes; rounding would otherwise leave the rate outside.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return low, high


@dataclass(frozen=True)
class TrialResult:
    """One episode: how it ended, when, and how the advice looked along the way."""

    seed: int
    outcome: str  # success | collision | timeout | off_course
    detail: str  # what it hit, for collisions
    time_s: float  # simulation seconds until the episode ended
    ticks: int
    advised_ticks: int  # ticks driven with a fresh instruction in use
    instruction_ages_s: tuple[float, ...] = field(default=())  # age at each advised tick
    frames_sent: int | None = None  # to the advisor: the load the car puts on it (None: not kept)
    frames_answered: int | None = None  # answers the car got (the rest superseded or lost)
    wall_s: float | None = None  # wall-clock seconds the episode took (paced: ~ time_s)

    @property
    def success(self) -> bool:
        return self.outcome == "success"


@dataclass(frozen=True)
class Summary:
    trials: int
    successes: int
    success_rate: float
    ci95: tuple[float, float]
    outcomes: dict[str, int]  # "collision:cone_large#2" style causes, successes included
    mean_time_s: float | None  # over successful trials
    advised_share: float  # advised ticks / all ticks
    age_s: dict[str, float] | None  # p50 / p90 / max of instruction age while advised
    frames_per_s: float | None = None  # sent to the advisor per second driven (None: not kept)
    answered_share: float | None = None  # of the frames sent, answered (None: not kept)

    def to_json(self) -> dict[str, object]:
        return {
            "trials": self.trials,
            "successes": self.successes,
            "success_rate": self.success_rate,
            "ci95": list(self.ci95),
            "outcomes": self.outcomes,
            "mean_time_s": self.mean_time_s,
            "advised_share": self.advised_share,
            "age_s": self.age_s,
            "frames_per_s": self.frames_per_s,
            "answered_share": self.answered_share,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Summary:
        """The inverse of to_json (a batch of an eval's results.json)."""
        names = [f.name for f in fields(cls)]
        return cls(**{**{name: data[name] for name in names}, "ci95": tuple(data["ci95"])})


def pooled(summaries: Sequence[Summary]) -> Summary:
    """One summary of several batches' trials (one trial on each of 40 scenes, say): counts and
    times over all of them, shares weighted by trials; ages and frame rates are not kept."""
    if not summaries:
        raise ValueError("no summaries to pool")
    trials = sum(s.trials for s in summaries)
    successes = sum(s.successes for s in summaries)
    causes: Counter[str] = Counter()
    for s in summaries:
        causes.update(s.outcomes)
    timed = sum(s.mean_time_s * s.successes for s in summaries if s.mean_time_s is not None)
    return Summary(
        trials=trials,
        successes=successes,
        success_rate=successes / trials,
        ci95=wilson_interval(successes, trials),
        outcomes=dict(sorted(causes.items())),
        mean_time_s=timed / successes if successes else None,
        advised_share=sum(s.advised_share * s.trials for s in summaries) / trials,
        age_s=None,
    )


def summarize(results: Sequence[TrialResult]) -> Summary:
    if not results:
        raise ValueError("no trials to summarise")
    successes = sum(result.success for result in results)
    causes = Counter(
        result.outcome if not result.detail else f"{result.outcome}:{_family(result.detail)}"
        for result in results
    )
    success_times = [result.time_s for result in results if result.success]
    ticks = sum(result.ticks for result in results)
    ages = sorted(age for result in results for age in result.instruction_ages_s)
    sent = [result.frames_sent for result in results]
    driven_s = sum(result.time_s for result in results)
    frames_per_s = (
        sum(n for n in sent if n is not None) / driven_s
        if driven_s > 0 and None not in sent
        else None
    )
    answered = [result.frames_answered for result in results]
    answered_share = (
        sum(n for n in answered if n is not None) / sum(n for n in sent if n is not None)
        if None not in answered and None not in sent and any(sent)
        else None
    )
    return Summary(
        trials=len(results),
        successes=successes,
        success_rate=successes / len(results),
        ci95=wilson_interval(successes, len(results)),
        outcomes=dict(sorted(causes.items())),
        mean_time_s=sum(success_times) / len(success_times) if success_times else None,
        advised_share=sum(result.advised_ticks for result in results) / ticks if ticks else 0.0,
        age_s={"p50": _quantile(ages, 0.5), "p90": _quantile(ages, 0.9), "max": ages[-1]}
        if ages
        else None,
        frames_per_s=frames_per_s,
        answered_share=answered_share,
    )


def _family(detail: str) -> str:
    """`cone_large#2` -> `cone_large`: count causes by kind of obstacle, not by instance."""
    return detail.split("#", 1)[0]


def _quantile(sorted_values: Sequence[float], q: float) -> float:
    index = min(len(sorted_values) - 1, max(0, math.ceil(q * len(sorted_values)) - 1))
    return sorted_values[index]
