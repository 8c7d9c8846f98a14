"""Fuzzing the advisor and the car over zenoh with the generators of `fuzz.py`: malformed and
mutated messages, each counted under the reason it was built for, none accepted, no crash,
while a normal car keeps driving advised on the same server.

The default run sends a few thousand of each (seconds); `-m slow` sends 10,000 of each.
Messages go in batches of at most 32 and the next batch waits until the receiver counted the
last: the server keeps one pending frame per vehicle and the car's ring holds 64, so an unpaced
flood would be (correctly) cut short, and the counters could not be compared with what was
sent.
"""

from __future__ import annotations

import asyncio
import collections
import threading
import time
from collections.abc import Callable, Iterator

import pytest
import zenoh

from advisor_server import AdvisorServer, ServerConfig
from advisor_server.backends import Advice, AdviceRequest
from shared import (
    MAX_MESSAGE_BYTES,
    Command,
    Frame,
    Instruction,
    InvalidImage,
    Keys,
    Mode,
    ProtocolError,
    decode_as,
    decode_jpeg,
    undeclare,
)
from tests.conftest import Loopback, wait_until
from tests.reliability.conftest import FastCar
from tests.reliability.fuzz import Case, car_reason, frame_cases, instruction_cases

KEYS = Keys()
BATCH = 32
SHORT = 3000
FULL = 10_000
BLOCK = zenoh.CongestionControl.BLOCK
FUZZ_VEHICLES = [f"fuzz-{i}" for i in range(BATCH)]


class RightBackend:
    name = "right"
    model = "right-1"

    async def start(self) -> None:
        return None

    async def advise(self, request: AdviceRequest) -> Advice:
        await asyncio.sleep(0.005)
        return Advice(Command.RIGHT, "right")

    async def ready(self) -> bool:
        return True

    async def close(self) -> None:
        return None


class Rig:
    """An in-process server on the loopback's peer and two real cars on its client."""

    def __init__(self, loopback: Loopback) -> None:
        config = ServerConfig(
            backend="oracle", session=loopback.server_config, http=None, max_vehicles=4096
        )
        self.loopback = loopback
        self.server = AdvisorServer(config, RightBackend(), loopback.server)
        self.server.start()
        self.cars = [FastCar(loopback.car, "good"), FastCar(loopback.car, "car-1")]
        self.genuine: collections.deque[bytes] = collections.deque(maxlen=50)
        self.genuine_count = 0
        self._genuine_seqs: set[int] = set()
        self.fuzz_answers = 0
        self._lock = threading.Lock()
        self._subs = [
            loopback.server.declare_subscriber(KEYS.instruction("car-1"), self._genuine),
            loopback.car.declare_subscriber(KEYS.all_of("instruction"), self._fuzzed),
        ]
        for car in self.cars:
            car.start()

    def _genuine(self, sample: zenoh.Sample) -> None:
        """The server's own answers to car-1 (the fuzzer's go to the same key: skip those)."""
        payload = sample.payload.to_bytes()
        try:
            answer = decode_as(payload, Instruction)
        except ProtocolError:
            return
        if answer.server != self.server.config.server_id:
            return
        with self._lock:
            if answer.frame_seq not in self._genuine_seqs:  # replays come back here too
                self._genuine_seqs.add(answer.frame_seq)
                self.genuine.append(payload)
                self.genuine_count += 1

    def _fuzzed(self, sample: zenoh.Sample) -> None:
        if KEYS.vehicle_of(str(sample.key_expr), "instruction") not in ("good", "car-1"):
            self.fuzz_answers += 1

    def replays(self) -> list[bytes]:
        with self._lock:
            return list(self.genuine)

    def close(self) -> None:
        for car in self.cars:
            car.close()
        for sub in self._subs:
            undeclare(sub)
        self.server.stop()


@pytest.fixture
def rig(loopback: Loopback) -> Iterator[Rig]:
    the_rig = Rig(loopback)
    try:
        assert wait_until(lambda: all(c.log.last_mode() is Mode.ADVISED for c in the_rig.cars), 10)
        yield the_rig
    finally:
        the_rig.close()


def test_the_generators_name_the_reasons_the_reference_code_gives() -> None:
    """Offline, no zenoh: every case's intended reason is what the codec, the JPEG check and
    the key check give, so the counter comparisons below test the receivers, not luck."""
    for case in frame_cases(2000, FUZZ_VEHICLES, seed=7):
        if case.kind == "bad_key":
            assert case.key_vehicle not in FUZZ_VEHICLES
            continue
        assert _server_reason(case) == case.reason, case.kind
    for case in instruction_cases(2000, "car-1", lambda: [], seed=7):
        if car_reason(case) == "malformed":
            with pytest.raises(ProtocolError) as err:
                decode_as(case.payload, Instruction)
            assert err.value.reason == case.reason, case.kind


def _server_reason(case: Case) -> str | None:
    if len(case.payload) > MAX_MESSAGE_BYTES:
        return "too_large"
    try:
        frame = decode_as(case.payload, Frame)
    except ProtocolError as err:
        return err.reason
    if frame.vehicle != case.key_vehicle:
        return "vehicle_mismatch"
    try:
        decode_jpeg(frame.image, frame.width, frame.height)
    except InvalidImage as err:
        return err.reason
    return None


def fuzz_server(rig: Rig, count: int, seed: int) -> dict[str, object]:
    stats = rig.server.stats
    before = collections.Counter(stats.frames_dropped.by_label("reason"))
    good = rig.cars[0]
    answers_before = len(good.link.ages_s)
    expected: collections.Counter[str] = collections.Counter()
    kinds: collections.Counter[str] = collections.Counter()
    sent = 0
    t0 = time.monotonic()
    session = rig.loopback.car

    def counted() -> int:
        now = collections.Counter(stats.frames_dropped.by_label("reason"))
        now.subtract(before)
        return int(sum(v for r, v in now.items() if r != "superseded"))

    cases = frame_cases(count, FUZZ_VEHICLES, seed=seed)
    for case in cases:
        # BLOCK: zenoh's default for put drops under congestion (after a 4 MiB case), and a
        # message the transport dropped could not be compared with the receiver's counters.
        session.put(
            f"{KEYS.prefix}/{case.key_vehicle}/frame", case.payload, congestion_control=BLOCK
        )
        expected[str(case.reason)] += 1
        kinds[case.kind] += 1
        sent += 1
        if sent % BATCH == 0 or sent == count:
            assert wait_until(_reached(counted, sent), 10, 0.001), (
                f"server counted {counted()} of {sent}"
            )
    elapsed_s = time.monotonic() - t0
    assert wait_until(lambda: counted() == sent, 10, 0.001)
    got = collections.Counter(stats.frames_dropped.by_label("reason"))
    got.subtract(before)
    got_reasons = {r: int(v) for r, v in got.items() if v and r != "superseded"}
    fuzz_counts = rig.server.slots.counts()
    answers = len(good.link.ages_s) - answers_before
    figures = {
        "sent": sent,
        "seconds": round(elapsed_s, 2),
        "by_reason": dict(sorted(got_reasons.items())),
        "classes": dict(sorted(kinds.items())),
        "good_car_answers": answers,
        "good_car_answers_per_s": round(answers / elapsed_s, 1),
    }
    print("server fuzz:", figures)
    assert got_reasons == dict(expected)  # every one under its own reason
    assert all(fuzz_counts[v].superseded == 0 for v in FUZZ_VEHICLES if v in fuzz_counts)
    assert rig.fuzz_answers == 0  # none accepted: no fuzz vehicle was ever answered
    # Normal traffic kept flowing: about --advise-hz answers a second for the good car.
    assert answers >= 0.5 * 10 * elapsed_s, answers
    assert good.error is None and good.loop.ticks_by_mode[Mode.STOPPED] == 0
    return figures


def fuzz_car(rig: Rig, count: int, seed: int) -> dict[str, object]:
    car = rig.cars[1]
    cache = car.loop.cache
    before = collections.Counter(cache.rejected)
    accepted_before, genuine_before = cache.accepted, rig.genuine_count
    publisher = rig.loopback.server.declare_publisher(
        KEYS.instruction("car-1"), congestion_control=BLOCK
    )
    expected: collections.Counter[str] = collections.Counter()
    kinds: collections.Counter[str] = collections.Counter()
    sent = 0
    t0 = time.monotonic()

    def counted() -> int:
        return int(sum(cache.rejected.values()) - sum(before.values()))

    try:
        for case in instruction_cases(count, "car-1", rig.replays, seed=seed):
            publisher.put(case.payload)
            reason = car_reason(case)
            expected["older_or_late" if isinstance(reason, tuple) else reason] += 1
            kinds[case.kind] += 1
            sent += 1
            if sent % BATCH == 0 or sent == count:
                assert wait_until(_reached(counted, sent), 10, 0.001), (
                    f"car counted {counted()} of {sent}"
                )
    finally:
        undeclare(publisher)
    elapsed_s = time.monotonic() - t0
    got = collections.Counter(cache.rejected)
    got.subtract(before)
    accepted = cache.accepted - accepted_before
    genuine = rig.genuine_count - genuine_before
    figures = {
        "sent": sent,
        "seconds": round(elapsed_s, 2),
        "by_reason": dict(sorted((r, int(v)) for r, v in got.items())),
        "classes": dict(sorted(kinds.items())),
        "genuine_answers": genuine,
        "accepted": accepted,
        "advised_share": round(car.loop.ticks_by_mode[Mode.ADVISED] / car.loop.ticks, 3),
    }
    print("car fuzz:", figures)
    assert got["malformed"] == expected["malformed"]
    assert got["wrong_vehicle"] == expected["wrong_vehicle"]
    # Forged frames are unknown; replays are older than the one in use, or already late.
    assert got["unknown_frame"] == expected["unknown_frame"]
    assert got["late"] + got["older_frame"] == expected["older_or_late"]
    assert counted() == sent
    # None accepted: only genuine answers were, and no forged command (all LEFT) was used.
    # (+1: one genuine answer may be in flight when the two counters are read.)
    assert accepted <= genuine + 1 and accepted >= 0.5 * 10 * elapsed_s
    assert Command.LEFT not in car.policy.calls
    assert car.error is None and car.loop.ticks_by_mode[Mode.STOPPED] == 0
    return figures


def test_fuzz_server_and_car_short(rig: Rig) -> None:
    fuzz_server(rig, SHORT, seed=1)
    fuzz_car(rig, SHORT, seed=1)


@pytest.mark.slow
def test_fuzz_server_and_car_full(rig: Rig) -> None:
    fuzz_server(rig, FULL, seed=2)
    fuzz_car(rig, FULL, seed=2)


def _reached(counted: Callable[[], int], n: int) -> Callable[[], bool]:
    """A predicate: at least `n` counted (bound now, not when a loop variable moves on)."""
    return lambda: counted() >= n
