"""Zenoh sessions from a small typed config, from CLI flags, or from a user's json5 file.

Sessions are always opened through `open_session`, a context manager that closes them: an
unclosed session keeps non-daemon threads alive and the interpreter hangs at exit.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import ipaddress
import json
import logging
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal, Protocol

import zenoh

from shared.errors import ConfigError

log = logging.getLogger(__name__)

Mode = Literal["peer", "client", "router"]
MODES: tuple[Mode, ...] = ("peer", "client", "router")


@dataclasses.dataclass(frozen=True, slots=True)
class TlsFiles:
    """PEM files for `tls/...` endpoints. `cert` + `key` identify this side (a listener always
    needs them; a connecting side needs them for mutual TLS). `root_ca` verifies the other side."""

    root_ca: Path
    cert: Path | None = None
    key: Path | None = None
    mutual: bool = False

    def __post_init__(self) -> None:
        if (self.cert is None) != (self.key is None):
            raise ConfigError("TLS needs both a certificate and its private key, or neither")
        if self.mutual and self.cert is None:
            raise ConfigError("mutual TLS needs this side's certificate and private key")
        for path in (self.root_ca, self.cert, self.key):
            if path is not None and not path.is_file():
                raise ConfigError(f"TLS file not found: {path}")


@dataclasses.dataclass(frozen=True, slots=True)
class SessionConfig:
    """What codriver needs to say about a zenoh session. Fields set here override `json5_file`.

    A `client` session fails to open while its router is unreachable; a `peer` that connects
    opens anyway and keeps retrying every `retry_max_ms` at most, which is what a car wants: it
    drives on its own until the advisor appears, and finds a restarted advisor within a second.
    """

    mode: Mode | None = "peer"  # None: the json5 file's mode, else zenoh's default (peer)
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    tls: TlsFiles | None = None
    json5_file: Path | None = None
    retry_max_ms: int = 1000

    def __post_init__(self) -> None:
        if self.mode is not None and self.mode not in MODES:
            raise ConfigError(f"zenoh mode {self.mode!r} is not one of {', '.join(MODES)}")
        for endpoint in (*self.listen, *self.connect):
            if "/" not in endpoint:
                raise ConfigError(f"zenoh endpoint {endpoint!r} must look like tcp/127.0.0.1:7447")
        if self.retry_max_ms < 1:
            raise ConfigError("retry_max_ms must be >= 1")
        if self.json5_file is not None and not self.json5_file.is_file():
            raise ConfigError(f"zenoh config file not found: {self.json5_file}")

    def to_zenoh(self) -> zenoh.Config:
        if self.json5_file is not None:
            try:
                config = zenoh.Config.from_file(str(self.json5_file))
            except zenoh.ZError as err:
                raise ConfigError(f"cannot read zenoh config {self.json5_file}: {err}") from err
        else:
            config = zenoh.Config()
        settings: dict[str, object] = {
            "scouting/multicast/enabled": self.multicast_scouting,
            "connect/retry": {
                "period_init_ms": min(250, self.retry_max_ms),
                "period_max_ms": self.retry_max_ms,
                "period_increase_factor": 2,
            },
        }
        if self.mode is not None:
            settings["mode"] = self.mode
        if self.listen:
            settings["listen/endpoints"] = list(self.listen)
        if self.connect:
            settings["connect/endpoints"] = list(self.connect)
        if self.tls is not None:
            settings.update(_tls_settings(self.tls, listening=bool(self.listen)))
        for key, value in settings.items():
            config.insert_json5(key, json.dumps(value))
        return config


def _tls_settings(tls: TlsFiles, *, listening: bool) -> dict[str, object]:
    prefix = "transport/link/tls/"
    settings: dict[str, object] = {prefix + "root_ca_certificate": str(tls.root_ca)}
    if tls.cert is not None and tls.key is not None:
        if listening:
            settings[prefix + "listen_certificate"] = str(tls.cert)
            settings[prefix + "listen_private_key"] = str(tls.key)
        settings[prefix + "connect_certificate"] = str(tls.cert)
        settings[prefix + "connect_private_key"] = str(tls.key)
    if tls.mutual:  # never switch off mutual TLS that a json5 file asks for
        settings[prefix + "enable_mtls"] = True
    return settings


class Declared(Protocol):
    """A zenoh publisher, subscriber, queryable or liveliness token."""

    def undeclare(self) -> None: ...


def undeclare(*entities: Declared) -> None:
    """Undeclare each, in order (zenoh's stubs leave `undeclare` untyped; this is typed)."""
    for entity in entities:
        entity.undeclare()


def has_subscribers(publisher: zenoh.Publisher) -> bool:
    """Whether a subscriber matches `publisher`'s key right now. The status is an object with
    `.matching` (the design brief, section 8), though zenoh's stub calls it a bool."""
    status: Any = publisher.matching_status
    return bool(status.matching)


def is_loopback_host(host: str) -> bool:
    """`localhost`, 127.0.0.0/8 or ::1; a wildcard (0.0.0.0, ::) or any other name is not."""
    host = host.strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


# Transports that carry no encryption of their own; tls and quic do, unix sockets stay local.
PLAIN_TRANSPORTS = ("tcp", "udp", "ws")


def exposed_endpoints(endpoints: tuple[str, ...]) -> tuple[str, ...]:
    """The endpoints that listen in plain text on an address other than loopback."""
    exposed = []
    for endpoint in endpoints:
        transport, _, address = endpoint.partition("/")
        host = address.split("#")[0].split("?")[0].rpartition(":")[0]
        if transport in PLAIN_TRANSPORTS and not is_loopback_host(host):
            exposed.append(endpoint)
    return tuple(exposed)


def warn_if_exposed(config: SessionConfig) -> bool:
    """One warning when `config` listens in plain text beyond this machine (the flags'
    endpoints; a json5 file's are its author's choice); whether it warned."""
    exposed = exposed_endpoints(config.listen)
    if exposed:
        log.warning(
            "zenoh listens on %s without TLS: anyone on that network can read the camera frames "
            "and publish instructions to the cars; see docs/deploy.md (TLS and access control)",
            ", ".join(exposed),
        )
    return bool(exposed)


@contextlib.contextmanager
def open_session(config: SessionConfig) -> Iterator[zenoh.Session]:
    """Open a session and always close it (warning first if it is exposed)."""
    warn_if_exposed(config)
    try:
        session = zenoh.open(config.to_zenoh())
    except zenoh.ZError as err:
        raise ConfigError(f"cannot open zenoh session{_endpoints(config)}: {_reason(err)}") from err
    try:
        yield session
    finally:
        session.close()


def _endpoints(config: SessionConfig) -> str:
    named = [f"{verb} {', '.join(eps)}" for verb, eps in (("connect", config.connect),
             ("listen", config.listen)) if eps]  # fmt: skip
    if config.json5_file is not None:
        named.append(f"config {config.json5_file}")
    return f" ({'; '.join(named)})" if named else ""


def _reason(err: zenoh.ZError) -> str:
    """zenoh's message without the Rust source location it ends with."""
    return re.sub(r"\s+at \S+\.rs:\d+\.?\s*$", "", str(err)).strip()


def add_session_args(parser: argparse.ArgumentParser, *, mode: Mode) -> None:
    """The zenoh flags both CLIs share; `mode` is this program's default, used unless --mode or
    a --zenoh-config file says otherwise."""
    group = parser.add_argument_group("zenoh")
    group.add_argument(
        "--mode", choices=MODES, default=None,
        help=f"session mode (default: the --zenoh-config file's, else {mode})",
    )  # fmt: skip
    parser.set_defaults(zenoh_default_mode=mode)
    group.add_argument(
        "--listen", action="append", default=[], metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tls/0.0.0.0:7447 (repeatable; default: none)",
    )  # fmt: skip
    group.add_argument(
        "--connect", action="append", default=[], metavar="ENDPOINT",
        help="endpoint to connect to, e.g. tls/192.168.1.10:7447 (repeatable; default: none)",
    )  # fmt: skip
    group.add_argument(
        "--scouting", action="store_true", help="enable multicast scouting (off by default)"
    )
    group.add_argument(
        "--zenoh-config", type=Path, metavar="FILE", help="a zenoh json5 file (default: none)"
    )
    none = " (default: none)"
    group.add_argument("--tls-root-ca", type=Path, metavar="PEM", help="CA that signs peers" + none)
    group.add_argument(
        "--tls-cert", type=Path, metavar="PEM", help="this side's certificate" + none
    )
    group.add_argument("--tls-key", type=Path, metavar="PEM", help="this side's private key" + none)
    group.add_argument("--mtls", action="store_true", help="require certificates on both sides")


def session_config_from_args(args: argparse.Namespace) -> SessionConfig:
    tls = None
    if args.tls_root_ca is not None:
        tls = TlsFiles(args.tls_root_ca, args.tls_cert, args.tls_key, mutual=args.mtls)
    elif args.tls_cert or args.tls_key or args.mtls:
        raise ConfigError("TLS options need --tls-root-ca")
    mode = args.mode
    if mode is None and args.zenoh_config is None:
        mode = args.zenoh_default_mode
    return SessionConfig(
        mode=mode,
        listen=tuple(args.listen),
        connect=tuple(args.connect),
        multicast_scouting=args.scouting,
        tls=tls,
        json5_file=args.zenoh_config,
    )
