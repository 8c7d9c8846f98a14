"""Frame intake: the zenoh callback's hand-off and the per-vehicle latest-frame slot.

The callback runs on zenoh's threads, where slow work stalls the whole session, so it only
copies the payload into its vehicle's slot (replacing, and counting, an older pending one) and
wakes the event loop once. Decoding and everything else happen on the loop.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import threading
import time
from collections.abc import Callable

import zenoh

from shared import MAX_MESSAGE_BYTES, Keys

log = logging.getLogger(__name__)


class Offer(enum.Enum):
    STORED = "stored"
    SUPERSEDED = "superseded"  # replaced the vehicle's older pending frame
    REFUSED = "refused"  # the vehicle table is full


@dataclasses.dataclass(frozen=True, slots=True)
class RawFrame:
    """A payload as it arrived, with the server's receive time."""

    vehicle: str  # from the key expression
    payload: bytes
    t_recv_ns: int


@dataclasses.dataclass(slots=True)
class VehicleCounts:
    received: int = 0
    superseded: int = 0
    last_recv_ns: int = 0


class LatestSlots:
    """At most one pending frame per vehicle; a newer one supersedes the older. Thread-safe.

    Also counts, per vehicle, frames received and superseded, for at most `max_vehicles`
    vehicles at once (a flood of made-up vehicle ids cannot grow memory without bound).
    """

    def __init__(self, wake: Callable[[], None], max_vehicles: int) -> None:
        self._wake = wake
        self._max_vehicles = max_vehicles
        self._slots: dict[str, RawFrame] = {}
        self._counts: dict[str, VehicleCounts] = {}
        self._wake_pending = False
        self._lock = threading.Lock()

    def offer(self, frame: RawFrame) -> Offer:
        """Store `frame` unless the vehicle table is full."""
        with self._lock:
            counts = self._counts.get(frame.vehicle)
            if counts is None:
                if len(self._counts) >= self._max_vehicles:
                    return Offer.REFUSED
                counts = self._counts[frame.vehicle] = VehicleCounts()
            counts.received += 1
            counts.last_recv_ns = frame.t_recv_ns
            superseded = frame.vehicle in self._slots
            if superseded:
                counts.superseded += 1
            self._slots[frame.vehicle] = frame
            wake = not self._wake_pending
            self._wake_pending = True
        if wake:
            self._wake()
        return Offer.SUPERSEDED if superseded else Offer.STORED

    def woken(self) -> list[str]:
        """Called by the loop on wake-up: the vehicles with a pending frame; re-arms the wake."""
        with self._lock:
            self._wake_pending = False
            return list(self._slots)

    def take(self, vehicle: str) -> RawFrame | None:
        with self._lock:
            return self._slots.pop(vehicle, None)

    def has(self, vehicle: str) -> bool:
        with self._lock:
            return vehicle in self._slots

    def counts(self) -> dict[str, VehicleCounts]:
        with self._lock:
            return {v: dataclasses.replace(c) for v, c in self._counts.items()}

    def forget_idle(self, older_than_ns: int) -> list[str]:
        """Drop vehicles last heard before `older_than_ns` with nothing pending."""
        with self._lock:
            idle = [
                v
                for v, c in self._counts.items()
                if c.last_recv_ns < older_than_ns and v not in self._slots
            ]
            for vehicle in idle:
                del self._counts[vehicle]
            return idle

    def pending(self) -> int:
        with self._lock:
            return len(self._slots)


class OncePerInterval:
    """Logs a warning at most once per cause per interval: never a flood from bad input."""

    def __init__(self, interval_s: float = 60.0) -> None:
        self._interval_ns = int(interval_s * 1e9)
        self._last_ns: dict[str, int] = {}
        self._lock = threading.Lock()

    def warn(self, cause: str, message: str) -> bool:
        now = time.monotonic_ns()
        with self._lock:
            last = self._last_ns.get(cause)
            if last is not None and now - last < self._interval_ns:
                return False
            self._last_ns[cause] = now
        log.warning("%s (logged once a minute per cause)", message)
        return True


def frame_callback(
    keys: Keys,
    slots: LatestSlots,
    on_received: Callable[[], None],
    on_dropped: Callable[[str, str], None],
    owns: Callable[[str], bool] = lambda vehicle: True,
) -> Callable[[zenoh.Sample], None]:
    """The subscriber callback: vehicle id from the key, size check, whether this replica
    answers that car (`owns`, advisor_server.fleet), copy, hand-off."""

    def on_sample(sample: zenoh.Sample) -> None:
        t_recv_ns = time.monotonic_ns()
        on_received()
        key = str(sample.key_expr)
        vehicle = keys.vehicle_of(key, "frame")
        if vehicle is None:
            on_dropped("bad_key", f"frame on an invalid key {key[:80]!r}")
            return
        if len(sample.payload) > MAX_MESSAGE_BYTES:
            on_dropped("too_large", f"frame from {vehicle} over {MAX_MESSAGE_BYTES} bytes")
            return
        if not owns(vehicle):
            on_dropped("not_owner", vehicle)
            return
        offer = slots.offer(RawFrame(vehicle, sample.payload.to_bytes(), t_recv_ns))
        if offer is Offer.SUPERSEDED:
            on_dropped("superseded", vehicle)
        elif offer is Offer.REFUSED:
            on_dropped("too_many_vehicles", f"frame from {vehicle}: the vehicle table is full")

    return on_sample
