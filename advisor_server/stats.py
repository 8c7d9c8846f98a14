"""The server's named, counted events and timings: one object, read by /metrics and the bench."""

from __future__ import annotations

import collections
import threading

from advisor_server.metrics import Counter, Histogram

RESERVOIR = 50_000  # recent per-frame timings kept for percentiles (bounded memory)


class ServerStats:
    def __init__(self) -> None:
        self.frames_received = Counter(
            "codriver_advisor_frames_received_total", "Frames that arrived on a frame key."
        )
        self.frames_dropped = Counter(
            "codriver_advisor_frames_dropped_total",
            "Frames not answered, by reason (superseded, or why the frame was invalid).",
        )
        self.instructions = Counter(
            "codriver_advisor_instructions_total",
            "Instructions published, by command (none: no usable answer).",
        )
        self.no_command = Counter(
            "codriver_advisor_no_command_total",
            "Instructions without a command, by reason (timeout, http_503, refusal, ...).",
        )
        self.backend_errors = Counter(
            "codriver_advisor_backend_errors_total", "Backend failures and timeouts, by reason."
        )
        self.http_unauthorized = Counter(
            "codriver_advisor_http_unauthorized_total", "HTTP requests refused for a bad token."
        )
        self.model_latency = Histogram(
            "codriver_advisor_backend_latency_seconds", "Time the backend took for one frame."
        )
        self.total_latency = Histogram(
            "codriver_advisor_frame_latency_seconds", "Frame receive to instruction published."
        )
        self.overhead = Histogram(
            "codriver_advisor_overhead_seconds",
            "Per-frame server time excluding the model and the wait for the vehicle's own "
            "previous request.",
        )
        self._lock = threading.Lock()
        self._overhead_ns: collections.deque[int] = collections.deque(maxlen=RESERVOIR)

    def record_timing(self, total_ns: int, model_ns: int, own_wait_ns: int) -> None:
        overhead_ns = max(0, total_ns - model_ns - own_wait_ns)
        self.model_latency.observe(model_ns / 1e9)
        self.total_latency.observe(total_ns / 1e9)
        self.overhead.observe(overhead_ns / 1e9)
        with self._lock:
            self._overhead_ns.append(overhead_ns)

    def overhead_samples_ns(self) -> list[int]:
        with self._lock:
            return list(self._overhead_ns)

    def metrics(self) -> list[Counter | Histogram]:
        return [
            self.frames_received,
            self.frames_dropped,
            self.instructions,
            self.no_command,
            self.backend_errors,
            self.http_unauthorized,
            self.model_latency,
            self.total_latency,
            self.overhead,
        ]
