"""The server over the in-process zenoh loopback: answers, limits, drops, errors, presence."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import msgpack
import pytest
import zenoh

from advisor_server import Advice, AdviceRequest, AdvisorServer, BackendError
from shared import MAX_MESSAGE_BYTES, Command, Instruction, encode
from tests.advisor_server.conftest import KEYS, Car, FakeBackend, frame, jpeg
from tests.conftest import Loopback, wait_until

Start = Callable[..., AdvisorServer]


def test_oracle_answer_echoes_the_frame(start_server: Start, car: Car) -> None:
    server = start_server()
    car.send(frame("car-1", 7, {"oracle": "LEFT"}))
    (answer,) = car.collect(1)
    assert (answer.vehicle, answer.frame_seq, answer.t_capture_ns) == ("car-1", 7, 1_000_007)
    assert answer.command is Command.LEFT
    assert (answer.backend, answer.model, answer.server) == ("oracle", "ground-truth", "srv-test")
    assert 0 < answer.t_server_recv_ns <= answer.t_server_done_ns
    assert answer.confidence == 1.0
    assert server.stats.instructions.get(command="LEFT") == 1


def test_oracle_says_how_far_its_answer_holds(start_server: Start, car: Car) -> None:
    start_server()
    car.send(frame("car-1", 1, {"oracle": "RIGHT", "oracle_valid_for_m": 2.5}))
    car.send(frame("car-2", 1, {"oracle": "RIGHT", "oracle_valid_for_m": "far"}))
    answers = {a.vehicle: a for a in car.collect(2)}
    assert answers["car-1"].valid_for_m == 2.5
    assert answers["car-2"].valid_for_m is None and answers["car-2"].command is Command.RIGHT


def test_oracle_names_the_next_decision_when_the_frame_does(start_server: Start, car: Car) -> None:
    start_server()
    ahead = {"oracle": "RIGHT", "oracle_valid_for_m": 2.5}
    car.send(frame("car-1", 1, {**ahead, "oracle_then": "LEFT", "oracle_then_valid_for_m": 6.0}))
    car.send(frame("car-2", 1, {**ahead, "oracle_then": "LEFT", "oracle_then_valid_for_m": 1.0}))
    answers = {a.vehicle: a for a in car.collect(2)}
    assert (answers["car-1"].then_command, answers["car-1"].then_valid_for_m) == (Command.LEFT, 6.0)
    assert answers["car-2"].then_command is None, "a next decision ending before this one"
    assert answers["car-2"].command is Command.RIGHT


def test_no_oracle_label_gives_nil_with_reason(start_server: Start, car: Car) -> None:
    server = start_server()
    car.send(frame("car-1", 1))
    (answer,) = car.collect(1)
    assert answer.command is None
    assert answer.reasoning is not None and "no_oracle" in answer.reasoning
    assert server.stats.no_command.get(reason="no_oracle") == 1


def test_many_vehicles_each_get_their_latest_frame_answered(start_server: Start, car: Car) -> None:
    start_server(FakeBackend(delay_s=0.01), max_concurrency=8)
    vehicles = [f"car-{i}" for i in range(24)]
    for seq in range(1, 6):
        for vehicle in vehicles:
            car.send(frame(vehicle, seq))
    answers: dict[str, list[int]] = {v: [] for v in vehicles}
    deadline = time.monotonic() + 10
    while any(5 not in seqs for seqs in answers.values()) and time.monotonic() < deadline:
        for answer in car.collect(1, timeout_s=0.5):
            answers[answer.vehicle].append(answer.frame_seq)
    for vehicle, seqs in answers.items():
        assert seqs and seqs[-1] == 5, vehicle
        assert seqs == sorted(set(seqs)), vehicle  # never an older frame after a newer one


def test_slow_backend_keeps_only_the_latest_frame(start_server: Start, car: Car) -> None:
    server = start_server(FakeBackend(delay_s=0.3))
    for seq in range(1, 11):
        car.send(frame("car-1", seq))
        time.sleep(0.02)
    answers = car.collect(3, timeout_s=2)
    assert [a.frame_seq for a in answers][-1] == 10
    assert len(answers) <= 3  # the first frame, perhaps one in between, the last
    superseded = server.stats.frames_dropped.get(reason="superseded")
    assert superseded == 10 - len(answers)
    assert server.slots.counts()["car-1"].superseded == superseded


def test_a_slow_vehicle_never_delays_another(start_server: Start, car: Car) -> None:
    start_server(FakeBackend(), max_concurrency=4)
    car.send(frame("slow", 1, {"delay_s": 1.5}))
    time.sleep(0.05)
    t0 = time.monotonic()
    for seq in range(1, 6):
        car.send(frame("fast", seq))
        (answer,) = car.collect(1, timeout_s=2)
        assert (answer.vehicle, answer.frame_seq) == ("fast", seq)
    assert time.monotonic() - t0 < 1.0
    (late,) = car.collect(1, timeout_s=3)
    assert late.vehicle == "slow"


def test_inflight_per_vehicle_and_global_limits(start_server: Start, car: Car) -> None:
    backend = FakeBackend(delay_s=0.2)
    start_server(backend, max_inflight=2, max_concurrency=3)
    vehicles = ["a", "b", "c", "d"]
    for seq in range(1, 13):
        for vehicle in vehicles:
            car.send(frame(vehicle, seq))
        time.sleep(0.03)
    assert wait_until(lambda: backend.running == 0 and backend.calls >= 8, 5)
    assert backend.max_running == 3
    assert max(backend.max_running_by.values()) <= 2
    # Round-robin: every vehicle got a turn despite the global limit.
    answered = {a.vehicle for a in car.collect(backend.calls, timeout_s=1)}
    assert answered == set(vehicles)


def test_pipelining_runs_k_requests_of_one_vehicle(start_server: Start, car: Car) -> None:
    backend = FakeBackend(delay_s=0.2)
    start_server(backend, max_inflight=2, max_concurrency=8)
    for seq in range(1, 16):
        car.send(frame("car-1", seq))
        time.sleep(0.02)
    assert wait_until(lambda: backend.running == 0 and backend.calls >= 3, 5)
    assert backend.max_running_by["car-1"] == 2
    seqs = [a.frame_seq for a in car.collect(backend.calls, timeout_s=1)]
    assert seqs == sorted(seqs) and seqs[-1] == 15


def test_invalid_frames_are_counted_logged_once_and_survived(
    start_server: Start, car: Car, loopback: Loopback, caplog: pytest.LogCaptureFixture
) -> None:
    server = start_server()
    caplog.set_level(logging.WARNING, logger="advisor_server")
    bad = {
        "not_msgpack": b"\xc1\xc1\xc1",
        "kind": encode(
            Instruction(
                vehicle="car-1",
                frame_seq=1,
                t_capture_ns=1,
                backend="x",
                model="x",
                server="x",
                t_server_recv_ns=1,
                t_server_done_ns=1,
            )
        ),
        "missing_field": msgpack.packb({"v": 1, "kind": "frame", "vehicle": "car-1"}),
        "bad_jpeg": encode(frame("car-1", 1, image=b"\xff\xd8 not a jpeg")),
        "size_mismatch": encode(frame("car-1", 1, image=jpeg(32, 32))),
        "vehicle_mismatch": encode(frame("car-2", 1)),
    }
    for _ in range(3):
        for payload in bad.values():
            car.send_raw("car-1", payload)
            time.sleep(0.01)
    car.send_raw("car-1", b"x" * (MAX_MESSAGE_BYTES + 1))
    loopback.car.put(  # not a valid vehicle id; BLOCK, as the Car's publishers do
        f"{KEYS.prefix}/{'x' * 65}/frame", b"", congestion_control=zenoh.CongestionControl.BLOCK
    )

    def dropped_for(reason: str) -> Callable[[], bool]:
        return lambda: server.stats.frames_dropped.get(reason=reason) >= 1

    for reason in bad:
        assert wait_until(dropped_for(reason)), reason
    assert wait_until(lambda: server.stats.frames_dropped.get(reason="too_large") == 1)
    assert wait_until(lambda: server.stats.frames_dropped.get(reason="bad_key") == 1)
    car.send(frame("car-1", 99, {"oracle": "RIGHT"}))
    (answer,) = car.collect(1)
    assert (answer.frame_seq, answer.command) == (99, Command.RIGHT)
    for reason in bad:
        logged = [r for r in caplog.records if f"({reason})" in r.getMessage()]
        assert len(logged) == 1, reason


def test_backend_error_and_timeout_give_nil_instructions(start_server: Start, car: Car) -> None:
    backend = FakeBackend()
    server = start_server(backend, timeout_s=0.3)
    backend.raise_error = BackendError("http_503", "overloaded")
    car.send(frame("car-1", 1))
    (answer,) = car.collect(1)
    assert answer.command is None and "http_503" in (answer.reasoning or "")
    backend.raise_error = RuntimeError("CUDA out of memory")
    car.send(frame("car-1", 2))
    (answer,) = car.collect(1)
    assert answer.command is None
    backend.raise_error = None
    t0 = time.monotonic()
    car.send(frame("car-1", 3, {"delay_s": 5}))
    (answer,) = car.collect(1)
    assert answer.command is None and answer.frame_seq == 3
    assert 0.25 < time.monotonic() - t0 < 1.5
    errors = server.stats.backend_errors
    assert errors.get(reason="http_503") == errors.get(reason="timeout") == 1
    assert errors.get(reason="exception_RuntimeError") == 1
    assert server.stats.no_command.get(reason="timeout") == 1


def test_liveliness_token_is_declared(start_server: Start, loopback: Loopback) -> None:
    start_server()

    def advisors() -> list[str]:
        return [
            str(r.ok.key_expr) for r in loopback.car.liveliness().get(KEYS.all_advisors()) if r.ok
        ]

    assert wait_until(lambda: advisors() == ["codriver/@advisor/srv-test"])


def test_reasoning_is_bounded(start_server: Start, car: Car) -> None:
    class Verbose(FakeBackend):
        async def advise(self, request: AdviceRequest) -> Advice:
            return Advice(Command.RIGHT, "x" * 10_000)

    start_server(Verbose())
    car.send(frame("car-1", 1))
    (answer,) = car.collect(1)
    assert answer.reasoning is not None and len(answer.reasoning) == 4096


def test_stop_is_idempotent_and_start_errors_surface(loopback: Loopback) -> None:
    from tests.advisor_server.conftest import server_config

    class Broken(FakeBackend):
        async def start(self) -> None:
            raise BackendError("connection", "no model server")

    server = AdvisorServer(server_config(loopback), Broken(), loopback.server)
    with pytest.raises(BackendError):
        server.start()
    server.stop()
