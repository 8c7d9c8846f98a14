"""`codriver-server`: flags, config file and env merge; the ready line; clean SIGTERM exit."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import cast

import httpx
import pytest

from advisor_server import AdvisorServer, ServerConfig
from advisor_server.cli import config_from_args, http_notice
from advisor_server.prompts import COT, NAIVE, load_prompt
from shared import ConfigError
from tests.conftest import free_tcp_port


def test_defaults_flags_and_http_off() -> None:
    config, level = config_from_args(["--listen", "tcp/127.0.0.1:7447"])
    assert config.backend == "vision" and config.http == ("127.0.0.1", 8000)
    assert config.session.listen == ("tcp/127.0.0.1:7447",) and config.session.mode == "peer"
    assert level == "INFO"
    config, _ = config_from_args(["--http", "off", "--backend", "oracle", "--max-inflight", "2"])
    assert config.http is None and config.backend == "oracle" and config.max_inflight == 2


def test_config_file_then_flags_win(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "advisor.json"
    path.write_text(
        json.dumps(
            {
                "backend": "openai",
                "base-url": "http://127.0.0.1:9000/v1",
                "model": "qwen2-vl",
                "constrain": "choice",
                "timeout": 4,
                "listen": ["tcp/127.0.0.1:7000"],
                "max_concurrency": 3,
            }
        )
    )
    monkeypatch.setenv("CODRIVER_TOKEN", "from-the-env")
    config, _ = config_from_args(["--config", str(path), "--max-concurrency", "5"])
    assert (config.backend, config.openai.model, config.openai.constrain) == (
        "openai", "qwen2-vl", "choice",
    )  # fmt: skip
    assert config.openai.base_url == "http://127.0.0.1:9000/v1" and config.timeout_s == 4
    assert config.max_concurrency == 5  # the flag beats the file
    assert config.session.listen == ("tcp/127.0.0.1:7000",)
    assert config.token == "from-the-env"
    toml = tmp_path / "advisor.toml"
    toml.write_text('backend = "oracle"\nhttp = "off"\n')
    config, _ = config_from_args(["--config", str(toml), "--token", "from-the-flag"])
    assert config.backend == "oracle" and config.http is None and config.token == "from-the-flag"


@pytest.mark.parametrize(
    "argv",
    [
        ["--http", "nonsense"],
        ["--max-inflight", "0"],
        ["--server-id", "bad/id"],
        ["--backend", "transformers"],  # needs --model-dir
        ["--token", "short"],
        ["--prompt", "/no/such/prompt.txt"],
        ["--answer-delay", "-1"],
        ["--answer-delay", "nan"],
        ["--answer-delay", "30"],  # not below --timeout (30 s): every answer would time out
    ],
)
def test_bad_settings_are_config_errors(argv: list[str]) -> None:
    with pytest.raises(ConfigError):
        config, _ = config_from_args(argv)
        load_prompt(config.prompt, config.context)


def test_unknown_file_setting(tmp_path: Path) -> None:
    path = tmp_path / "bad.json"
    path.write_text('{"backnd": "vision"}')
    with pytest.raises(ConfigError, match="backnd"):
        config_from_args(["--config", str(path)])


def test_prompts(tmp_path: Path) -> None:
    assert load_prompt("naive", "x") == NAIVE.replace("$options", "LEFT, MIDDLE, or RIGHT")
    cot = load_prompt("cot", "A toy car drives through a hallway that might have obstacles.")
    assert cot.startswith("A toy car drives through a hallway") and "5. Output" in cot
    context = "A toy car drives through a hallway that might have obstacles."
    assert cot == COT.replace("$context", context).replace("$options", "LEFT, MIDDLE, or RIGHT")
    template = tmp_path / "prompt.txt"
    template.write_text("$context Answer $options only. Costs $$0.")
    assert (
        load_prompt(str(template), "Hall.") == "Hall. Answer LEFT, MIDDLE, or RIGHT only. Costs $0."
    )
    template.write_text("Hello $unknown")
    with pytest.raises(ConfigError, match="placeholder"):
        load_prompt(str(template), "x")


def test_process_prints_ready_and_stops_on_sigterm() -> None:
    zenoh_port, http_port = free_tcp_port(), free_tcp_port()
    process = subprocess.Popen(
        [
            sys.executable, "-m", "advisor_server.cli", "--backend", "oracle",
            "--listen", f"tcp/127.0.0.1:{zenoh_port}", "--http", f"127.0.0.1:{http_port}",
        ],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "CODRIVER_TOKEN": ""},
    )  # fmt: skip
    try:
        assert process.stdout is not None
        line = process.stdout.readline()
        assert line.startswith("advisor ready: backend=oracle")
        assert f"listening=tcp/127.0.0.1:{zenoh_port}" in line
        assert f"http=http://127.0.0.1:{http_port}" in line
        assert httpx.get(f"http://127.0.0.1:{http_port}/healthz").json()["ok"]
        t0 = time.monotonic()
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=15) == 0
        assert time.monotonic() - t0 < 10
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


def test_process_exits_2_on_bad_config() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "advisor_server.cli", "--max-inflight", "0", "--http", "off"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert done.returncode == 2 and "--max-inflight" in done.stderr


@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.10", "[::]", "gpu-box.lan"])
def test_http_beyond_loopback_is_never_open_by_default(host: str) -> None:
    config, _ = config_from_args(["--http", f"{host}:8000"])
    assert config.token is not None and len(config.token) >= 24 and config.token_generated
    other, _ = config_from_args(["--http", f"{host}:8000"])
    assert other.token != config.token  # made up per run, never a fixed default
    given, _ = config_from_args(["--http", f"{host}:8000", "--token", "a-token-of-mine"])
    assert given.token == "a-token-of-mine" and not given.token_generated
    opened, _ = config_from_args(["--http", f"{host}:8000", "--insecure-http"])
    assert opened.token is None and opened.insecure_http


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost", "[::1]"])
def test_http_on_loopback_needs_no_token(host: str) -> None:
    config, _ = config_from_args(["--http", f"{host}:8000"])
    assert config.token is None and not config.token_generated and not config.insecure_http


@dataclasses.dataclass
class StartedServer:
    config: ServerConfig
    http_url: str | None


def test_the_made_up_token_is_printed_once_with_the_dashboard_url() -> None:
    config, _ = config_from_args(["--http", "0.0.0.0:8000"])
    notice = http_notice(cast(AdvisorServer, StartedServer(config, "http://0.0.0.0:8000")))
    assert notice is not None and f":8000/?token={config.token}" in notice
    assert "0.0.0.0" not in notice  # the machine's name, which a browser elsewhere can use
    opened, _ = config_from_args(["--http", "0.0.0.0:8000", "--insecure-http"])
    warning = http_notice(cast(AdvisorServer, StartedServer(opened, "http://0.0.0.0:8000")))
    assert warning is not None and "no token" in warning and "frames" in warning
    local, _ = config_from_args(["--http", "127.0.0.1:8000"])
    assert http_notice(cast(AdvisorServer, StartedServer(local, "http://127.0.0.1:8000"))) is None


def test_insecure_http_is_a_flag_only(tmp_path: Path) -> None:
    path = tmp_path / "advisor.json"
    path.write_text('{"insecure_http": true}')
    with pytest.raises(ConfigError, match="insecure_http"):
        config_from_args(["--config", str(path)])


def test_help_shows_every_default() -> None:
    from advisor_server.cli import build_parser

    for action in build_parser()._actions:
        if not action.option_strings or action.nargs == 0:  # --help and on/off switches
            continue
        assert action.help is not None and "default" in action.help, action.option_strings


def test_an_endpoint_where_nothing_listens_is_named() -> None:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    done = subprocess.run(
        [sys.executable, "-m", "advisor_server.cli", "--mode", "client", "--connect", endpoint,
         "--http", "off"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert done.returncode == 2
    (line,) = [li for li in done.stderr.splitlines() if li.startswith("codriver-server:")]
    assert endpoint in line and ".rs:" not in line and "Traceback" not in done.stderr
