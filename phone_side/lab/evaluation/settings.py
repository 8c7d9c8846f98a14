"""What defines a batch of evaluation trials, declared once beside the car's DriveSettings."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from phone_side.car.settings import DriveSettings
from shared import DEFAULT_PREFIX, declared, setting

AdvisorKind = Literal["none", "server", "fixed"]
LatencySource = Literal["model", "measured", "paced"]


@dataclass(frozen=True)
class TrialSettings:
    """Everything that defines a batch of trials except the seeds: the scene, the advisor as
    the trial models it, and how the car drives (its DriveSettings, declared once)."""

    scenario: str
    advisor: AdvisorKind = "none"
    latency_s: float = setting(
        0.0, "advisor latency in simulation time", unit="s", flag="--latency"
    )
    latency_p90_s: float | None = setting(
        None, "each answer's latency drawn from a lognormal with median --latency and this "
        "90th percentile", unit="s", flag="--latency-p90", none="constant",
    )  # fmt: skip
    latency_source: LatencySource = setting(
        "model", "model: --latency (and --latency-p90) in simulation time; measured: the "
        "advisor's real time from send to answer, counted as simulation time; paced: that, "
        "with the simulation held to the wall clock's pace, so the server carries the car's "
        "real load (a load test: one worker per core)",
    )  # fmt: skip
    error_rate: float = setting(0.0, "chance an answer is flipped to a wrong one", metavar="P")
    error_run_s: float = setting(
        0.0, "misreadings come in runs this long on average; 0: each answer on its own", unit="s"
    )
    key_prefix: str = DEFAULT_PREFIX  # the advisor's; each started advisor gets its own
    fixed_command: str | None = None  # advisor "fixed": this instruction for every frame
    driving: DriveSettings = field(default_factory=DriveSettings)

    def __post_init__(self) -> None:
        if self.latency_s < 0:
            raise ValueError("--latency must be >= 0 s")
        if self.latency_p90_s is not None and not self.latency_p90_s > self.latency_s > 0:
            raise ValueError("--latency-p90 needs a --latency above 0 and below it")
        if not 0.0 <= self.error_rate <= 1.0:
            raise ValueError("--error-rate must be in 0..1")
        if self.error_run_s < 0:
            raise ValueError("--error-run must be >= 0 s")

    def describe(self) -> str:
        if self.advisor == "none":
            return f"{self.scenario} policy alone"
        if self.advisor == "fixed":
            return f"{self.scenario} instructed {self.fixed_command}"
        latency = self.latency_source if self.latency_source != "model" else f"{self.latency_s:g} s"
        if self.latency_p90_s is not None and self.latency_source == "model":
            latency += f" (p90 {self.latency_p90_s:g} s)"
        return (
            f"{self.scenario} advised, latency {latency}, errors {self.error_rate:g}"
            f"{f' in {self.error_run_s:g} s runs' if self.error_run_s else ''}, "
            f"max age {self.driving.max_age_s:g} s, in flight {self.driving.inflight}"
        )

    def drive(self, **changes: Any) -> TrialSettings:
        """These settings with some DriveSettings changed."""
        return replace(self, driving=replace(self.driving, **changes))

    def to_json(self) -> dict[str, object]:
        """One flat map: the trial's own fields, then the driving ones."""
        own = dataclasses.asdict(self)
        driving = own.pop("driving")
        return {**own, **driving}

    def flags_changed(self) -> str:
        """The settings that differ from their defaults, as flags with their units
        ("latency 2 s, max-age 3 s"); empty when all are defaults."""
        values = self.changed()
        parts = []
        for item in (*declared(TrialSettings), *declared(DriveSettings)):
            if item.name not in values:
                continue
            value = values[item.name]
            text = f"{value:g}" if isinstance(value, float) else str(value)
            parts.append(
                f"{item.flag.removeprefix('--')} {text}{' s' if item.spec.unit == 's' else ''}"
            )
        return ", ".join(parts)

    def changed(self) -> dict[str, object]:
        """The fields that differ from their defaults (a new field leaves old keys alone)."""
        defaults = TrialSettings(self.scenario).to_json()
        return {k: v for k, v in self.to_json().items() if k == "scenario" or defaults[k] != v}
