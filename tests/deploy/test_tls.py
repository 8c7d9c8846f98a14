"""TLS and mutual TLS between a car and a server with certificates from deploy/make-certs.sh.

The server is a listening peer and the car a client, as in a direct (router-less) deployment: a
client whose handshake fails cannot open at all, which is the clearest "cannot connect".
"""

from __future__ import annotations

from pathlib import Path

import pytest
import zenoh

from shared import ConfigError, Keys, SessionConfig, TlsFiles, has_subscribers, open_session
from tests.conftest import free_tcp_port, wait_until
from tests.deploy.conftest import tls_of

KEYS = Keys()


def _server(certs: Path, *, mutual: bool) -> tuple[str, SessionConfig]:
    endpoint = f"tls/localhost:{free_tcp_port()}"
    return endpoint, SessionConfig(listen=(endpoint,), tls=tls_of(certs, "advisor", mutual=mutual))


def _round_trip(server: zenoh.Session, car: zenoh.Session) -> None:
    """A frame reaches the server and an instruction comes back."""
    frames: list[bytes] = []
    instructions: list[bytes] = []
    server.declare_subscriber(KEYS.all_of("frame"), lambda s: frames.append(s.payload.to_bytes()))
    car.declare_subscriber(
        KEYS.instruction("car-01"), lambda s: instructions.append(s.payload.to_bytes())
    )
    frame_pub = car.declare_publisher(KEYS.frame("car-01"))
    assert wait_until(lambda: has_subscribers(frame_pub), timeout_s=5)
    frame_pub.put(b"frame")
    assert wait_until(lambda: frames == [b"frame"], timeout_s=5)
    instruction_pub = server.declare_publisher(KEYS.instruction("car-01"))
    assert wait_until(lambda: has_subscribers(instruction_pub), timeout_s=5)
    instruction_pub.put(b"LEFT")
    assert wait_until(lambda: instructions == [b"LEFT"], timeout_s=5)


def test_tls_car_verifies_the_server_and_talks(certs: Path) -> None:
    endpoint, server_config = _server(certs, mutual=False)
    car_config = SessionConfig(
        mode="client", connect=(endpoint,), tls=TlsFiles(root_ca=certs / "ca.pem")
    )
    with open_session(server_config) as server, open_session(car_config) as car:
        _round_trip(server, car)


def test_mutual_tls_car_and_server_talk(certs: Path) -> None:
    endpoint, server_config = _server(certs, mutual=True)
    car_config = SessionConfig(mode="client", connect=(endpoint,), tls=tls_of(certs, "car-01"))
    with open_session(server_config) as server, open_session(car_config) as car:
        _round_trip(server, car)


def test_tls_car_that_does_not_trust_the_server_cannot_connect(certs: Path, other_ca: Path) -> None:
    endpoint, server_config = _server(certs, mutual=False)
    car_config = SessionConfig(
        mode="client", connect=(endpoint,), tls=TlsFiles(root_ca=other_ca / "ca.pem")
    )
    with open_session(server_config), pytest.raises(ConfigError), open_session(car_config):
        pass


@pytest.mark.parametrize("which", ["no certificate", "certificate of another CA"])
def test_mutual_tls_refuses_a_car_without_a_valid_certificate(
    certs: Path, other_ca: Path, which: str
) -> None:
    endpoint, server_config = _server(certs, mutual=True)
    if which == "no certificate":
        tls = TlsFiles(root_ca=certs / "ca.pem")
    else:  # trusts our CA, but its own certificate is signed by another one
        tls = TlsFiles(certs / "ca.pem", other_ca / "car-01.pem", other_ca / "car-01.key", True)
    car_config = SessionConfig(mode="client", connect=(endpoint,), tls=tls)
    with open_session(server_config), pytest.raises(ConfigError), open_session(car_config):
        pass


def test_a_car_over_plain_tcp_cannot_reach_a_tls_server(certs: Path) -> None:
    endpoint, server_config = _server(certs, mutual=True)
    plain = endpoint.replace("tls/localhost", "tcp/127.0.0.1")
    car_config = SessionConfig(mode="client", connect=(plain,))
    with open_session(server_config), pytest.raises(ConfigError), open_session(car_config):
        pass
