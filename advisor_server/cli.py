"""`codriver-server`: the advisor as a process.

Settings come from defaults, then `--config FILE`, then the flags actually given. When the
server answers frames it prints one line, `advisor ready: backend=... listening=... http=...`,
on stdout (flushed) for a parent process to wait for; logs go to stderr. SIGTERM and SIGINT
stop it cleanly (the zenoh session is closed); the exit status is 0 then, 2 for a bad
configuration.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import secrets
import signal
import socket
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from advisor_server.config import TOKEN_ENV, OpenAIOptions, ServerConfig, load_file
from advisor_server.service import AdvisorServer
from shared import (
    CodriverError,
    ConfigError,
    add_session_args,
    add_setting_args,
    given_settings,
    is_loopback_host,
    missing_extra,
    session_config_from_args,
    settings_from_mapping,
)

log = logging.getLogger("advisor_server")
PATH_KEYS = ("zenoh_config", "tls_root_ca", "tls_cert", "tls_key")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="codriver-server", description="The codriver advisor: frames in, instructions out."
    )
    parser.add_argument(
        "--config", type=Path, metavar="FILE", help="JSON or TOML settings (default: none)"
    )
    parser.add_argument(
        "--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"),
        help="log level (default: INFO)",
    )  # fmt: skip
    advisor = parser.add_argument_group("advisor")
    add_setting_args(advisor, ServerConfig)
    advisor.add_argument(
        "--insecure-http", action="store_true",
        help="serve --http on a non-loopback address with no token (anyone who can reach it "
        "sees every car's frames); without it such a server makes up a token and prints it",
    )  # fmt: skip
    add_setting_args(parser.add_argument_group("openai backend"), OpenAIOptions)
    add_session_args(parser, mode="peer")
    return parser


def config_from_args(argv: Sequence[str] | None = None) -> tuple[ServerConfig, str]:
    """The validated config and the `log_level`; raises ConfigError.

    A file setting applies where its flag was not given; zenoh settings in the file use the
    zenoh flags' names (`listen`, `connect`, `mode`, `zenoh_config`, `tls_root_ca`, ...).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    from_file: dict[str, Any] = {}
    if args.config is not None:
        from_file = load_file(args.config)
        session_keys = set(vars(parser.parse_args([]))) - {"config", "log_level", "insecure_http"}
        for key in session_keys & set(from_file):
            value = from_file.pop(key)
            if getattr(args, key) == parser.get_default(key):
                setattr(args, key, Path(value) if key in PATH_KEYS else value)
    flags = {**given_settings(ServerConfig, args), **given_settings(OpenAIOptions, args)}
    try:
        config = ServerConfig.from_mapping(
            _with_flags(from_file, flags), session_config_from_args(args)
        )
    except ConfigError as err:
        raise ConfigError(f"{args.config}: {err}" if args.config else str(err)) from None
    if config.token is None and os.environ.get(TOKEN_ENV):
        config = dataclasses.replace(config, token=os.environ[TOKEN_ENV])
    return secure_http(config, insecure=args.insecure_http), args.log_level


def secure_http(config: ServerConfig, *, insecure: bool) -> ServerConfig:
    """HTTP beyond loopback is never open by default: with no token, one is made up for this
    run (printed once with the dashboard URL, as notebook servers do) unless `insecure`."""
    if config.http is None or config.token is not None or is_loopback_host(config.http[0]):
        return config
    if insecure:
        return dataclasses.replace(config, insecure_http=True)
    return dataclasses.replace(config, token=secrets.token_urlsafe(24), token_generated=True)


def http_notice(server: AdvisorServer) -> str | None:
    """What to tell the user about HTTP access once the server is up, if anything."""
    config, url = server.config, server.http_url
    if url is None or config.http is None:
        return None
    if config.insecure_http:
        return (
            f"warning: HTTP on {url} has no token (--insecure-http): anyone who can reach it "
            "sees every car's camera frames and can ask for advice"
        )
    if config.token_generated:
        host = config.http[0]
        if host in ("0.0.0.0", "::", ""):
            url = f"http://{socket.gethostname()}:{url.rpartition(':')[2]}"
        return (
            f"HTTP needs a token; none was given (--token or {TOKEN_ENV}), so this run's is "
            f"made up. Dashboard: {url}/?token={config.token}"
        )
    return None


def _with_flags(from_file: dict[str, Any], flags: dict[str, Any]) -> dict[str, Any]:
    """The file's values, then the flags given over them (a flag beats the file however the
    file spells the setting)."""
    server, rest = settings_from_mapping(ServerConfig, from_file)
    openai, unknown = settings_from_mapping(OpenAIOptions, rest)
    return {**server, **openai, **unknown, **flags}


def ready_line(server: AdvisorServer) -> str:
    listening = ",".join(server.config.session.listen) or "-"
    http = server.http_url or "off"
    return f"advisor ready: backend={server.backend.name} listening={listening} http={http}"


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(
        level=logging.INFO,
        stream=sys.stderr,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    try:
        config, level = config_from_args(argv)
    except ConfigError as err:
        print(f"codriver-server: {err}", file=sys.stderr)
        return 2
    logging.getLogger().setLevel(level)
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())
    try:
        server = AdvisorServer(config)
        server.start()
    except (CodriverError, OSError) as err:
        print(f"codriver-server: {err}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as err:  # HTTP or a backend this install has not the packages for
        message = missing_extra(err)
        if message is None:
            raise
        print(f"codriver-server: {message}", file=sys.stderr)
        return 2
    try:
        print(ready_line(server), flush=True)
        log.info("%s", ready_line(server))
        notice = http_notice(server)
        if notice is not None:
            print(f"codriver-server: {notice}", file=sys.stderr, flush=True)
        while not stop.wait(0.5):
            pass
        log.info("stopping")
    finally:
        server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
