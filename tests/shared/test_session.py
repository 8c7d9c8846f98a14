"""Session configuration from fields, flags and json5 files; sessions always close."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import pytest

from shared import (
    ConfigError,
    SessionConfig,
    TlsFiles,
    add_session_args,
    exposed_endpoints,
    has_subscribers,
    is_loopback_host,
    open_session,
    session_config_from_args,
    warn_if_exposed,
)
from tests.conftest import free_tcp_port, wait_until


def _parse(*argv: str) -> SessionConfig:
    parser = argparse.ArgumentParser()
    add_session_args(parser, mode="client")
    return session_config_from_args(parser.parse_args(list(argv)))


def test_flags_become_a_config() -> None:
    config = _parse("--connect", "tcp/127.0.0.1:7447", "--connect", "tcp/[::1]:7447")
    assert config.mode == "client"
    assert config.connect == ("tcp/127.0.0.1:7447", "tcp/[::1]:7447")
    assert config.multicast_scouting is False
    zenoh_json = json.loads(config.to_zenoh().get_json("connect/endpoints"))
    assert zenoh_json == ["tcp/127.0.0.1:7447", "tcp/[::1]:7447"]
    assert config.to_zenoh().get_json("scouting/multicast/enabled") == "false"


def test_json5_file_is_the_base_and_fields_override(tmp_path: Path) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text('{ mode: "router", // a comment\n metadata: { name: "lab" } }')
    config = SessionConfig(mode="peer", json5_file=path).to_zenoh()
    assert json.loads(config.get_json("mode")) == "peer"
    assert json.loads(config.get_json("metadata")) == {"name": "lab"}


def test_the_file_mode_stands_unless_a_flag_overrides_it(tmp_path: Path) -> None:
    path = tmp_path / "router.json5"
    path.write_text('{ mode: "router" }')
    from_file = _parse("--zenoh-config", str(path)).to_zenoh()
    assert json.loads(from_file.get_json("mode")) == "router"
    overridden = _parse("--zenoh-config", str(path), "--mode", "peer").to_zenoh()
    assert json.loads(overridden.get_json("mode")) == "peer"
    assert _parse().mode == "client"


def test_bad_configs_say_what_is_wrong(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="endpoint"):
        SessionConfig(connect=("127.0.0.1:7447",))
    with pytest.raises(ConfigError, match="not found"):
        SessionConfig(json5_file=tmp_path / "missing.json5")
    broken = tmp_path / "broken.json5"
    broken.write_text("{ mode: ")
    with pytest.raises(ConfigError, match=r"broken\.json5"):
        SessionConfig(json5_file=broken).to_zenoh()
    with pytest.raises(ConfigError, match="TLS file not found"):
        TlsFiles(root_ca=tmp_path / "ca.pem")
    with pytest.raises(ConfigError, match="--tls-root-ca"):
        _parse("--mtls")


def test_tls_files_land_in_the_zenoh_config(tmp_path: Path) -> None:
    for name in ("ca.pem", "car.pem", "car.key"):
        (tmp_path / name).write_text("-")
    tls = TlsFiles(tmp_path / "ca.pem", tmp_path / "car.pem", tmp_path / "car.key", mutual=True)
    config = SessionConfig(mode="client", connect=("tls/localhost:7447",), tls=tls).to_zenoh()
    link = json.loads(config.get_json("transport/link/tls"))
    assert link["root_ca_certificate"] == str(tmp_path / "ca.pem")
    assert link["connect_certificate"] == str(tmp_path / "car.pem")
    assert link["enable_mtls"] is True
    path = tmp_path / "mtls.json5"
    path.write_text("{ transport: { link: { tls: { enable_mtls: true } } } }")
    one_sided = SessionConfig(json5_file=path, tls=TlsFiles(tmp_path / "ca.pem")).to_zenoh()
    assert json.loads(one_sided.get_json("transport/link/tls/enable_mtls")) is True


def test_sessions_are_closed_by_the_context_manager() -> None:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    with open_session(SessionConfig(listen=(endpoint,))) as session:
        session.liveliness().declare_token("codriver/@advisor/t")
        assert not session.is_closed()
    assert session.is_closed()


def test_a_client_needs_its_router_but_a_connecting_peer_waits_for_it() -> None:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    client = SessionConfig(mode="client", connect=(endpoint,))
    with pytest.raises(ConfigError, match="cannot open zenoh session"), open_session(client):
        pass
    car = SessionConfig(mode="peer", listen=("tcp/127.0.0.1:0",), connect=(endpoint,))
    with open_session(car) as car_session:
        got: list[bytes] = []
        car_session.declare_subscriber(
            "codriver/c/instruction", lambda s: got.append(s.payload.to_bytes())
        )
        with open_session(SessionConfig(listen=(endpoint,))) as server:
            publisher = server.declare_publisher("codriver/c/instruction")
            assert wait_until(lambda: has_subscribers(publisher), timeout_s=5)
            publisher.put(b"late but found")
            assert wait_until(lambda: got == [b"late but found"], timeout_s=5)


def test_plain_listeners_beyond_loopback_are_exposed() -> None:
    endpoints = (
        "tcp/127.0.0.1:7447", "tcp/[::1]:7447", "tcp/localhost:7447", "tls/0.0.0.0:7447",
        "quic/[::]:7447", "tcp/0.0.0.0:7447", "udp/192.168.1.4:7447", "tcp/[::]:7447#iface=eth0",
        "unixsock-stream//tmp/codriver.sock",
    )  # fmt: skip
    assert exposed_endpoints(endpoints) == (
        "tcp/0.0.0.0:7447", "udp/192.168.1.4:7447", "tcp/[::]:7447#iface=eth0",
    )  # fmt: skip
    assert is_loopback_host("127.0.0.2") and not is_loopback_host("gpu-box.lan")


def test_a_plain_listener_beyond_loopback_warns_once(caplog: pytest.LogCaptureFixture) -> None:
    """(open_session calls this first; the test does not open a port beyond loopback.)"""
    caplog.set_level(logging.WARNING, logger="shared.session")
    with open_session(SessionConfig(listen=("tcp/127.0.0.1:0",))):
        pass
    assert not caplog.records
    assert warn_if_exposed(SessionConfig(listen=("tcp/0.0.0.0:7447", "tls/0.0.0.0:7448")))
    (record,) = caplog.records
    assert "tcp/0.0.0.0:7447 without TLS" in record.message
    assert "docs/deploy.md" in record.message
