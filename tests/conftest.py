"""Fixtures every test can use: an in-process zenoh loopback and bounded waiting.

The advisor side is a peer listening on 127.0.0.1, the car side a client connecting to it, with
multicast scouting off so parallel test runs never find each other. Teardown closes both.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import pytest
import zenoh

from shared import SessionConfig, open_session

pytest_plugins = ["tests.policy_fixtures"]


def free_tcp_port() -> int:
    """A port that was free a moment ago on 127.0.0.1 (zenoh cannot report a port-0 choice)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def wait_until(predicate: Callable[[], bool], timeout_s: float = 5.0, step_s: float = 0.01) -> bool:
    """Poll `predicate` until it holds or `timeout_s` passes; returns whether it held."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step_s)
    return predicate()


@dataclass
class Loopback:
    endpoint: str
    server: zenoh.Session
    car: zenoh.Session
    server_config: SessionConfig
    car_config: SessionConfig


def loopback_configs() -> tuple[str, SessionConfig, SessionConfig]:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    return (
        endpoint,
        SessionConfig(mode="peer", listen=(endpoint,)),
        SessionConfig(mode="client", connect=(endpoint,)),
    )


@pytest.fixture
def loopback() -> Iterator[Loopback]:
    """A listening advisor-side peer and a car-side client connected to it."""
    endpoint, server_config, car_config = loopback_configs()
    with open_session(server_config) as server, open_session(car_config) as car:
        yield Loopback(endpoint, server, car, server_config, car_config)
