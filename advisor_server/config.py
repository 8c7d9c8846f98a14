"""The server's settings, declared once as typed dataclass fields and validated at start-up.

The CLI's flags, a `--config FILE` (JSON or TOML, keys spelled like the fields or the flags with
`_`) and the settings table in docs/advisor.md are all built from these declarations.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from shared import (
    DEFAULT_PREFIX,
    ConfigError,
    Keys,
    SessionConfig,
    is_valid_id,
    setting,
    settings_from_mapping,
)

BackendName = Literal["vision", "openai", "transformers", "oracle"]
BACKENDS: tuple[BackendName, ...] = typing.get_args(BackendName)
TokenField = Literal["max_tokens", "max_completion_tokens", "none"]
TOKEN_FIELDS: tuple[TokenField, ...] = typing.get_args(TokenField)
Constrain = Literal["none", "json_schema", "choice"]
CONSTRAINTS: tuple[Constrain, ...] = typing.get_args(Constrain)
TOKEN_ENV = "CODRIVER_TOKEN"


def parse_http(value: str | None) -> tuple[str, int] | None:
    """`HOST:PORT` to a pair; `off` (or none) disables HTTP. Port 0 picks a free one."""
    if value is None or value.strip().lower() in ("off", "none", ""):
        return None
    host, sep, port = value.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ConfigError(f"--http {value!r} must be HOST:PORT or off")
    return host.strip("[]"), int(port)


@dataclasses.dataclass(frozen=True, slots=True)
class OpenAIOptions:
    """How to talk to an OpenAI-compatible chat-completions server."""

    base_url: str = setting("http://127.0.0.1:8001/v1", "the server's API root", metavar="URL")
    model: str = setting("llava-hf/llava-1.5-7b-hf", "model name the server knows", metavar="NAME")
    api_key_env: str = setting("OPENAI_API_KEY", "environment variable with the key", metavar="VAR")
    # Ollama and LM Studio know only max_tokens; OpenAI reasoning models want
    # max_completion_tokens.
    token_field: TokenField = setting(
        "max_tokens", "the answer-length field: max_tokens, max_completion_tokens (OpenAI "
        "reasoning models) or none",
    )  # fmt: skip
    max_tokens: int = setting(
        512, "answer length limit (transformers: max new tokens)", metavar="N"
    )
    # Reasoning models reject any non-default temperature, so none is sent unless given.
    temperature: float | None = setting(None, "sampling temperature", metavar="T", none="omitted")
    constrain: Constrain = setting(
        "none", "json_schema (response_format with {reasoning, direction}), choice (vLLM's "
        "structured_outputs) or none",
    )  # fmt: skip

    def __post_init__(self) -> None:
        if not self.base_url.startswith(("http://", "https://")):
            raise ConfigError(f"--base-url {self.base_url!r} must start with http:// or https://")
        if not self.model:
            raise ConfigError("--model must not be empty")
        if self.token_field not in TOKEN_FIELDS:
            raise ConfigError(f"--token-field must be one of {', '.join(TOKEN_FIELDS)}")
        if not 1 <= self.max_tokens <= 32768:
            raise ConfigError("--max-tokens must be in 1..32768")
        if self.temperature is not None and not 0.0 <= self.temperature <= 2.0:
            raise ConfigError("--temperature must be in 0..2")
        if self.constrain not in CONSTRAINTS:
            raise ConfigError(f"--constrain must be one of {', '.join(CONSTRAINTS)}")


@dataclasses.dataclass(frozen=True, slots=True)
class ServerConfig:
    """Everything the advisor server needs; `http` None disables the HTTP app."""

    backend: BackendName = setting(
        "vision", "vision (the weight-free baseline), openai, transformers or oracle"
    )
    session: SessionConfig = dataclasses.field(default_factory=SessionConfig)
    http: tuple[str, int] | None = setting(
        ("127.0.0.1", 8000), "HTTP API and dashboard; off: none; port 0 picks one",
        metavar="HOST:PORT", parse=parse_http, shown="127.0.0.1:8000",
    )  # fmt: skip
    server_id: str = setting("advisor-1", "this server's id", metavar="ID")
    prefix: str = setting(DEFAULT_PREFIX, "key expression prefix")
    max_inflight: int = setting(1, "requests per vehicle at once (K > 1 pipelines)", metavar="K")
    max_concurrency: int = setting(8, "requests at once over all vehicles", metavar="N")
    timeout_s: float = setting(30.0, "per-frame budget", unit="s")
    answer_delay_s: float = setting(
        0.0, "load tests: each answer takes this much longer, holding its slot (a stand-in for "
        "a VLM's time; 0: none)", unit="s",
    )  # fmt: skip
    prompt: str = setting(
        "cot", "naive, cot, or a template file ($context, $options, $$)", metavar="naive|cot|FILE"
    )
    context: str = setting(
        "A toy car drives through a hallway that might have obstacles.",
        "the $context sentence of the prompt", metavar="TEXT", shown="the paper's",
    )  # fmt: skip
    token: str | None = setting(
        None, "bearer token for /v1/* and the dashboard", metavar="T",
        none=f"env {TOKEN_ENV}, else none",
    )  # fmt: skip
    max_vehicles: int = setting(1024, "vehicles tracked at once", metavar="N")
    vehicle_idle_s: float = setting(300.0, "forget a vehicle silent this long", unit="s")
    model_dir: Path | None = setting(
        None, "transformers backend: the model directory", metavar="DIR"
    )
    openai: OpenAIOptions = dataclasses.field(default_factory=OpenAIOptions)
    # Set by the CLI, never by a file: the user's "yes, open" for HTTP beyond loopback without
    # a token, and whether the token in use was made up for this run (printed once).
    insecure_http: bool = False
    token_generated: bool = False

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ConfigError(f"--backend {self.backend!r} is not one of {', '.join(BACKENDS)}")
        if not is_valid_id(self.server_id):
            raise ConfigError(f"--server-id {self.server_id!r}: 1-64 characters of [A-Za-z0-9_-]")
        try:
            Keys(self.prefix)
        except ValueError as err:
            raise ConfigError(str(err)) from None
        if not 1 <= self.max_inflight <= 64:
            raise ConfigError("--max-inflight must be in 1..64")
        if not 1 <= self.max_concurrency <= 4096:
            raise ConfigError("--max-concurrency must be in 1..4096")
        if not 0.0 < self.timeout_s <= 3600.0:
            raise ConfigError("--timeout must be in (0, 3600] seconds")
        if not 0.0 <= self.answer_delay_s < self.timeout_s:
            raise ConfigError("--answer-delay must be >= 0 s and below --timeout")
        if self.token is not None and len(self.token) < 8:
            raise ConfigError("--token must be at least 8 characters")
        if not 1 <= self.max_vehicles <= 100_000:
            raise ConfigError("--max-vehicles must be in 1..100000")
        if self.vehicle_idle_s <= 0:
            raise ConfigError("--vehicle-idle must be > 0 seconds")
        if self.backend == "transformers" and self.model_dir is None:
            raise ConfigError("--backend transformers needs --model-dir DIR")

    @property
    def keys(self) -> Keys:
        return Keys(self.prefix)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], session: SessionConfig) -> ServerConfig:
        """Build from loose values (a config file, flags), keyed by field or flag name, the
        openai backend's among them; an unknown key is an error."""
        server, rest = settings_from_mapping(cls, values)
        openai, unknown = settings_from_mapping(OpenAIOptions, rest)
        if unknown:
            raise ConfigError(f"unknown setting {sorted(unknown)[0]!r}")
        try:
            return cls(session=session, openai=OpenAIOptions(**openai), **server)
        except TypeError as err:
            raise ConfigError(f"invalid setting: {err}") from None


def load_file(path: Path) -> dict[str, Any]:
    """A config file: TOML when it ends in .toml, JSON otherwise. Keys may use '-' or '_'."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"cannot read config file {path}: {err.strerror}") from None
    try:
        data = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as err:
        raise ConfigError(f"config file {path} is not valid: {err}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path} must hold a map of settings")
    return {key.replace("-", "_"): value for key, value in data.items()}
