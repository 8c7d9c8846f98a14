"""The server's settings as typed dataclasses, validated once at start-up.

The CLI flags and a `--config FILE` (JSON or TOML, keys spelled like the flags with `_`) set the
same fields; `ServerConfig.from_mapping` is the one place that turns loose values into them.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from shared import DEFAULT_PREFIX, ConfigError, Keys, SessionConfig, is_valid_id

BACKENDS = ("vision", "openai", "transformers", "oracle")
TokenField = Literal["max_tokens", "max_completion_tokens", "none"]
TOKEN_FIELDS: tuple[TokenField, ...] = ("max_tokens", "max_completion_tokens", "none")
Constrain = Literal["none", "json_schema", "choice"]
CONSTRAINTS: tuple[Constrain, ...] = ("none", "json_schema", "choice")


@dataclasses.dataclass(frozen=True, slots=True)
class OpenAIOptions:
    """How to talk to an OpenAI-compatible chat-completions server.

    `token_field`: Ollama and LM Studio know only `max_tokens`; OpenAI reasoning models want
    `max_completion_tokens`. `temperature` None omits the field (reasoning models reject any
    non-default value). `constrain`: `json_schema` sends response_format with a {reasoning,
    direction} schema; `choice` sends vLLM's `structured_outputs` choice in extra_body.
    """

    base_url: str = "http://127.0.0.1:8001/v1"
    model: str = "llava-hf/llava-1.5-7b-hf"
    api_key_env: str = "OPENAI_API_KEY"
    token_field: TokenField = "max_tokens"
    max_tokens: int = 512
    temperature: float | None = None
    constrain: Constrain = "none"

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

    backend: str = "vision"
    session: SessionConfig = dataclasses.field(default_factory=SessionConfig)
    http: tuple[str, int] | None = ("127.0.0.1", 8000)
    server_id: str = "advisor-1"
    prefix: str = DEFAULT_PREFIX
    max_inflight: int = 1  # per vehicle
    max_concurrency: int = 8  # all vehicles together
    timeout_s: float = 30.0
    prompt: str = "cot"  # naive | cot | a template file path
    context: str = "A toy car drives through a hallway that might have obstacles."
    token: str | None = None
    max_vehicles: int = 1024
    vehicle_idle_s: float = 300.0  # forget a vehicle silent for this long
    model_dir: Path | None = None  # transformers backend
    openai: OpenAIOptions = dataclasses.field(default_factory=OpenAIOptions)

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
        """Build from flag-named values (CLI and config file merged); unknown keys are errors."""
        known_openai = {f.name for f in dataclasses.fields(OpenAIOptions)}
        direct = {f.name for f in dataclasses.fields(cls)} - {"session", "http", "openai"}
        server: dict[str, Any] = {}
        openai: dict[str, Any] = {}
        for key, value in values.items():
            if key in known_openai:
                openai[key] = value
            elif key == "http":
                server["http"] = parse_http(value)
            elif key in ("model_dir",):
                server[key] = None if value is None else Path(value)
            elif key in direct:
                server[key] = value
            else:
                raise ConfigError(f"unknown setting {key!r}")
        try:
            return cls(session=session, openai=OpenAIOptions(**openai), **server)
        except TypeError as err:
            raise ConfigError(f"invalid setting: {err}") from None


def parse_http(value: str | None) -> tuple[str, int] | None:
    """`HOST:PORT` to a pair; `off` (or none) disables HTTP. Port 0 picks a free one."""
    if value is None or value.strip().lower() in ("off", "none", ""):
        return None
    host, sep, port = value.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ConfigError(f"--http {value!r} must be HOST:PORT or off")
    return host.strip("[]"), int(port)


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
