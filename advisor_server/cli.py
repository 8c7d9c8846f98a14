"""`codriver-server`: the advisor as a process.

Settings come from defaults, then `--config FILE`, then the flags actually given. When the
server answers frames it prints one line, `advisor ready: backend=... listening=... http=...`,
on stdout (flushed) for a parent process to wait for; logs go to stderr. SIGTERM and SIGINT
stop it cleanly (the zenoh session is closed); the exit status is 0 then, 2 for a bad
configuration.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

from advisor_server.config import BACKENDS, CONSTRAINTS, TOKEN_FIELDS, ServerConfig, load_file
from advisor_server.service import AdvisorServer
from shared import CodriverError, ConfigError, add_session_args, session_config_from_args

log = logging.getLogger("advisor_server")
TOKEN_ENV = "CODRIVER_TOKEN"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="codriver-server", description="The codriver advisor: frames in, instructions out."
    )
    parser.add_argument("--config", type=Path, metavar="FILE", help="JSON or TOML settings")
    add = parser.add_argument_group("advisor").add_argument
    add("--backend", choices=BACKENDS, help="vision (default), openai, transformers, oracle")
    add("--http", metavar="HOST:PORT", help="HTTP API and dashboard (127.0.0.1:8000), or off")
    add("--server-id", metavar="ID", help="this server's id (advisor-1)")
    add("--prefix", metavar="PREFIX", help="key expression prefix (codriver)")
    add("--max-inflight", type=int, metavar="K", help="requests per vehicle at once (1)")
    add("--max-concurrency", type=int, metavar="N", help="requests at once, all vehicles (8)")
    add("--timeout", dest="timeout_s", type=float, metavar="S", help="per-frame budget (30)")
    add("--prompt", metavar="naive|cot|FILE", help="prompt, or a template file (cot)")
    add("--context", metavar="TEXT", help="the $context sentence of the prompt")
    add("--token", metavar="T", help=f"bearer token for /v1/* and / (or env {TOKEN_ENV})")
    add("--max-vehicles", type=int, metavar="N", help="vehicles tracked at once (1024)")
    add("--vehicle-idle", dest="vehicle_idle_s", type=float, metavar="S",
        help="forget a vehicle silent this long (300)")  # fmt: skip
    add("--model-dir", metavar="DIR", help="transformers: the model directory")
    add("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    model = parser.add_argument_group("openai backend").add_argument
    model("--base-url", metavar="URL", help="http://127.0.0.1:8001/v1")
    model("--model", metavar="NAME", help="model name the server knows")
    model("--api-key-env", metavar="VAR", help="environment variable with the key")
    model("--token-field", choices=TOKEN_FIELDS, help="max_tokens (default) or ...")
    model("--max-tokens", type=int, metavar="N", help="answer length limit (512)")
    model("--temperature", type=float, metavar="T", help="omitted unless given")
    model("--constrain", choices=CONSTRAINTS, help="json_schema, choice (vLLM) or none")
    add_session_args(parser, mode="peer")
    return parser


SERVER_KEYS = (
    "backend", "http", "server_id", "prefix", "max_inflight", "max_concurrency", "timeout_s",
    "prompt", "context", "token", "max_vehicles", "vehicle_idle_s", "model_dir", "base_url",
    "model", "api_key_env", "token_field", "max_tokens", "temperature", "constrain",
)  # fmt: skip
FILE_ALIASES = {"timeout": "timeout_s", "vehicle_idle": "vehicle_idle_s"}
PATH_KEYS = ("zenoh_config", "tls_root_ca", "tls_cert", "tls_key")


def config_from_args(argv: Sequence[str] | None = None) -> tuple[ServerConfig, str]:
    """The validated config and the `log_level`; raises ConfigError.

    A file setting applies where its flag was not given; zenoh settings in the file use the
    zenoh flags' names (`listen`, `connect`, `mode`, `zenoh_config`, `tls_root_ca`, ...).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.config is not None:
        from_file = {FILE_ALIASES.get(k, k): v for k, v in load_file(args.config).items()}
        settable = set(vars(args)) - {"config", "log_level"}
        unknown = set(from_file) - settable
        if unknown:
            raise ConfigError(f"{args.config}: unknown settings {', '.join(sorted(unknown))}")
        for key, value in from_file.items():
            if getattr(args, key) == parser.get_default(key):
                setattr(args, key, Path(value) if key in PATH_KEYS else value)
    server = {key: getattr(args, key) for key in SERVER_KEYS if getattr(args, key) is not None}
    if "token" not in server and os.environ.get(TOKEN_ENV):
        server["token"] = os.environ[TOKEN_ENV]
    config = ServerConfig.from_mapping(server, session_config_from_args(args))
    return config, args.log_level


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
    try:
        print(ready_line(server), flush=True)
        log.info("%s", ready_line(server))
        while not stop.wait(0.5):
            pass
        log.info("stopping")
    finally:
        server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
