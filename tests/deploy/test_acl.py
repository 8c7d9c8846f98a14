"""Access control in a fleet: the router config from deploy/make-router-config.py, run by a Python
router-mode session standing in for zenohd, with mutual TLS identities from make-certs.sh.

The cars and the advisor use the shipped deploy/zenoh/*-mtls.json5 files; only the certificate
paths and the endpoint are replaced (by the same flags the CLIs take). car-01 opens before the
router exists, as a car that boots before the network does.

A denial is checked by sending the forbidden message first and an allowed one right after on the
same link: once the allowed one has arrived, the forbidden one would have arrived before it.
A session hands its own puts to its own subscribers without the router, so every check listens
on a session other than the sender.
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest
import zenoh

from shared import Keys, SessionConfig, has_subscribers, open_session, undeclare
from tests.conftest import free_tcp_port, wait_until
from tests.deploy.conftest import DEPLOY, tls_of

KEYS = Keys()
WAIT_S = 10.0


@dataclass
class Inbox:
    """Payloads received per subscribed key expression."""

    got: dict[str, list[bytes]] = field(default_factory=dict)

    def listen(self, session: zenoh.Session, key: str) -> None:
        box = self.got.setdefault(key, [])
        session.declare_subscriber(key, lambda sample: box.append(sample.payload.to_bytes()))

    def arrived(self, key: str, payload: bytes) -> bool:
        return wait_until(lambda: payload in self.got[key], timeout_s=WAIT_S)


@dataclass
class Fleet:
    sessions: dict[str, zenoh.Session]
    inbox: dict[str, Inbox]

    def put_then_marker(self, who: str, key: str, payload: bytes, marker_key: str) -> bytes:
        """Put `payload` on `key`, then an allowed marker on `marker_key`; return the marker."""
        marker = b"marker-" + payload
        self.sessions[who].put(key, payload)
        self.sessions[who].put(marker_key, marker)
        return marker


def _router_config(tmp: Path, certs: Path, port: int) -> Path:
    text = subprocess.run(
        [sys.executable, str(DEPLOY / "make-router-config.py"),
         "--vehicle", "car-01", "--vehicle", "car-02",
         "--tls-dir", str(certs), "--listen", f"tls/127.0.0.1:{port}"],
        capture_output=True, text=True, check=True, timeout=30,
    ).stdout  # fmt: skip
    path = tmp / "router.json5"
    path.write_text(text)
    return path


def _member(name: str, certs: Path, endpoint: str, json5: str | None) -> SessionConfig:
    # The car file makes a peer; the others are clients, like the CLIs with --mode client.
    mode: Literal["peer", "client"] = "peer" if json5 == "car-mtls.json5" else "client"
    return SessionConfig(
        mode=mode,
        connect=(endpoint,),
        tls=tls_of(certs, name),
        json5_file=DEPLOY / "zenoh" / json5 if json5 else None,
    )


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory, certs: Path) -> Iterator[Fleet]:
    port = free_tcp_port()
    endpoint = f"tls/localhost:{port}"
    router_file = _router_config(tmp_path_factory.mktemp("router"), certs, port)
    members = {
        # A client: two peer cars never reach each other through a router (zenoh leaves peers to
        # connect directly, which the car file's no-listener, no-gossip settings prevent), so
        # only a client car shows that the rules, not the topology, stop car-01.
        "car-02": None,
        "advisor": "server-mtls.json5",
        "operator": None,
        "intruder": None,
    }
    with contextlib.ExitStack() as stack:
        sessions = {
            "car-01": stack.enter_context(
                open_session(_member("car-01", certs, endpoint, "car-mtls.json5"))
            )
        }
        stack.enter_context(open_session(SessionConfig(mode="router", json5_file=router_file)))
        for name, json5 in members.items():
            sessions[name] = stack.enter_context(
                open_session(_member(name, certs, endpoint, json5))
            )
        inbox = {name: Inbox() for name in sessions}
        inbox["advisor"].listen(sessions["advisor"], KEYS.all_of("frame"))
        inbox["operator"].listen(sessions["operator"], KEYS.all_of("telemetry"))
        for car in ("car-01", "car-02"):
            inbox[car].listen(sessions[car], KEYS.instruction(car))
            inbox[car].listen(sessions[car], KEYS.control(car))
        # car-01 also tries to eavesdrop on car-02.
        inbox["car-01"].listen(sessions["car-01"], KEYS.instruction("car-02"))
        inbox["intruder"].listen(sessions["intruder"], KEYS.all_of("frame"))
        # car-01 was retrying since before the router existed: wait until it is through.
        probe = sessions["car-01"].declare_publisher(KEYS.frame("car-01"))
        assert wait_until(lambda: has_subscribers(probe), timeout_s=WAIT_S)
        yield Fleet(sessions, inbox)


def test_cars_advisor_and_operator_work_normally(fleet: Fleet) -> None:
    s, inbox = fleet.sessions, fleet.inbox
    s["car-01"].put(KEYS.frame("car-01"), b"frame-1")
    assert inbox["advisor"].arrived(KEYS.all_of("frame"), b"frame-1")
    s["advisor"].put(KEYS.instruction("car-01"), b"LEFT")
    assert inbox["car-01"].arrived(KEYS.instruction("car-01"), b"LEFT")
    s["car-02"].put(KEYS.telemetry("car-02"), b"telemetry-2")
    assert inbox["operator"].arrived(KEYS.all_of("telemetry"), b"telemetry-2")
    s["operator"].put(KEYS.control("car-02"), b"stop")
    assert inbox["car-02"].arrived(KEYS.control("car-02"), b"stop")


def test_advisor_sees_which_cars_are_present(fleet: Fleet) -> None:
    present: list[str] = []
    fleet.sessions["advisor"].liveliness().declare_subscriber(
        KEYS.all_vehicles(), lambda sample: present.append(str(sample.key_expr)), history=True
    )
    token = fleet.sessions["car-02"].liveliness().declare_token(KEYS.vehicle_token("car-02"))
    try:
        assert wait_until(lambda: KEYS.vehicle_token("car-02") in present, timeout_s=WAIT_S)
    finally:
        undeclare(token)


def test_a_car_cannot_publish_frames_as_another_car(fleet: Fleet) -> None:
    marker = fleet.put_then_marker(
        "car-01", KEYS.frame("car-02"), b"forged-frame", KEYS.frame("car-01")
    )
    assert fleet.inbox["advisor"].arrived(KEYS.all_of("frame"), marker)
    assert b"forged-frame" not in fleet.inbox["advisor"].got[KEYS.all_of("frame")]


def test_a_car_cannot_publish_instructions(fleet: Fleet) -> None:
    # Toward another car, checked against an advisor instruction sent after it on the same path.
    fleet.sessions["car-01"].put(KEYS.instruction("car-02"), b"forged-RIGHT")
    fleet.sessions["advisor"].put(KEYS.instruction("car-02"), b"genuine-LEFT")
    box = fleet.inbox["car-02"]
    assert box.arrived(KEYS.instruction("car-02"), b"genuine-LEFT")
    assert b"forged-RIGHT" not in box.got[KEYS.instruction("car-02")]


def test_a_car_cannot_listen_to_another_cars_instructions(fleet: Fleet) -> None:
    fleet.sessions["advisor"].put(KEYS.instruction("car-02"), b"for-car-02")
    fleet.sessions["advisor"].put(KEYS.instruction("car-01"), b"for-car-01")
    assert fleet.inbox["car-01"].arrived(KEYS.instruction("car-01"), b"for-car-01")
    assert b"for-car-02" not in fleet.inbox["car-01"].got[KEYS.instruction("car-02")]


@pytest.mark.parametrize("who", ["car-01", "advisor", "intruder"])
def test_only_the_operator_may_send_control(fleet: Fleet, who: str) -> None:
    forged = f"stop-from-{who}".encode()
    fleet.sessions[who].put(KEYS.control("car-02"), forged)
    fleet.sessions["operator"].put(KEYS.control("car-02"), b"resume-after-" + forged)
    box = fleet.inbox["car-02"]
    assert box.arrived(KEYS.control("car-02"), b"resume-after-" + forged)
    assert forged not in box.got[KEYS.control("car-02")]


def test_a_certificate_without_rules_gets_nothing(fleet: Fleet) -> None:
    marker = fleet.put_then_marker(
        "intruder", KEYS.frame("car-01"), b"intruder-frame", KEYS.frame("car-01")
    )
    fleet.sessions["car-01"].put(KEYS.frame("car-01"), b"real-frame")
    assert fleet.inbox["advisor"].arrived(KEYS.all_of("frame"), b"real-frame")
    assert not {b"intruder-frame", marker} & set(fleet.inbox["advisor"].got[KEYS.all_of("frame")])
    # The router would have sent it to both at once; nothing later on that link can prove it did
    # not, so this one absence gets a short bounded wait.
    intruder_got = fleet.inbox["intruder"].got[KEYS.all_of("frame")]
    assert not wait_until(lambda: b"real-frame" in intruder_got, timeout_s=0.5)
