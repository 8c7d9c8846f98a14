"""Counters, gauges and histograms, rendered as Prometheus text exposition (format 0.0.4).

Written here rather than taken from prometheus-client: a few dozen lines, thread-safe (zenoh's
threads count intake events while the event loop counts the rest), no global registry.
"""

from __future__ import annotations

import bisect
import threading
from collections.abc import Callable, Iterable

Labels = tuple[tuple[str, str], ...]

# Seconds; spans a vision answer (~1 ms) to a slow chain-of-thought VLM (~10 s).
LATENCY_BUCKETS_S = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30)


def _labels(labels: Labels) -> str:
    if not labels:
        return ""
    inner = ",".join(f'{name}="{_escape(value)}"' for name, value in labels)
    return "{" + inner + "}"


def _escape(value: str) -> str:
    return value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")


class Counter:
    """A monotonically increasing count per label set."""

    def __init__(self, name: str, help_text: str) -> None:
        self.name = name
        self.help_text = help_text
        self._values: dict[Labels, float] = {}
        self._lock = threading.Lock()

    def inc(self, amount: float = 1.0, **labels: str) -> None:
        key = tuple(sorted(labels.items()))
        with self._lock:
            self._values[key] = self._values.get(key, 0.0) + amount

    def get(self, **labels: str) -> float:
        with self._lock:
            return self._values.get(tuple(sorted(labels.items())), 0.0)

    def by_label(self, label: str) -> dict[str, float]:
        """Totals keyed by one label's value, e.g. drops by reason."""
        totals: dict[str, float] = {}
        with self._lock:
            for key, value in self._values.items():
                name = dict(key).get(label, "")
                totals[name] = totals.get(name, 0.0) + value
        return totals

    def render(self) -> Iterable[str]:
        yield f"# HELP {self.name} {self.help_text}"
        yield f"# TYPE {self.name} counter"
        with self._lock:
            items = sorted(self._values.items())
        for key, value in items:
            yield f"{self.name}{_labels(key)} {value:g}"


class Gauge:
    """A value read when rendered (from a callback), one sample per label set."""

    def __init__(
        self, name: str, help_text: str, read: Callable[[], Iterable[tuple[Labels, float]]]
    ) -> None:
        self.name = name
        self.help_text = help_text
        self._read = read

    def render(self) -> Iterable[str]:
        yield f"# HELP {self.name} {self.help_text}"
        yield f"# TYPE {self.name} gauge"
        for key, value in self._read():
            yield f"{self.name}{_labels(key)} {value:g}"


class Histogram:
    """Cumulative buckets of observed seconds, one series (no labels)."""

    def __init__(
        self, name: str, help_text: str, buckets: tuple[float, ...] = LATENCY_BUCKETS_S
    ) -> None:
        self.name = name
        self.help_text = help_text
        self._bounds = buckets
        self._counts = [0] * (len(buckets) + 1)
        self._sum = 0.0
        self._lock = threading.Lock()

    def observe(self, value_s: float) -> None:
        with self._lock:
            self._counts[bisect.bisect_left(self._bounds, value_s)] += 1
            self._sum += value_s

    def render(self) -> Iterable[str]:
        yield f"# HELP {self.name} {self.help_text}"
        yield f"# TYPE {self.name} histogram"
        with self._lock:
            counts, total = list(self._counts), self._sum
        running = 0
        for bound, count in zip((*self._bounds, float("inf")), counts, strict=True):
            running += count
            le = "+Inf" if bound == float("inf") else f"{bound:g}"
            yield f'{self.name}_bucket{{le="{le}"}} {running}'
        yield f"{self.name}_sum {total:g}"
        yield f"{self.name}_count {running}"


Metric = Counter | Gauge | Histogram


def render(metrics: Iterable[Metric]) -> str:
    """The /metrics body."""
    lines: list[str] = []
    for metric in metrics:
        lines.extend(metric.render())
    return "\n".join(lines) + "\n"
