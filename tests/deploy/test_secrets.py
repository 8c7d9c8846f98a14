"""Secrets come from the environment or root-only files, never from command lines in the deploy
files, and the server never writes its token to its log."""

from __future__ import annotations

import configparser
import os
import signal
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import pytest
import yaml

from tests.conftest import free_tcp_port, wait_until
from tests.deploy.cli_flags import accepted_flags, used_flags
from tests.deploy.conftest import DEPLOY

SECRET_FLAGS = {"--token", "--api-key"}
SECRET_VARS = ("CODRIVER_TOKEN", "VLLM_API_KEY")
TOKEN = "tok-" + "x7Qm2vLp9sRfE4wZ"  # built in two parts so grep for it finds only this line


def _exec_start(unit: Path) -> str:
    parser = configparser.ConfigParser(interpolation=None, strict=False)
    parser.read_string(unit.read_text())
    return parser["Service"]["ExecStart"].replace("\\\n", " ")


def test_no_secret_is_passed_on_a_command_line() -> None:
    for unit in (DEPLOY / "systemd").glob("*.service"):
        assert not SECRET_FLAGS & used_flags(_exec_start(unit)), unit.name
    compose = yaml.safe_load((DEPLOY / "compose.yaml").read_text())
    for name, service in compose["services"].items():
        assert not SECRET_FLAGS & used_flags(service.get("command", [])), name


def test_env_templates_hold_no_secret_values() -> None:
    values = dict(
        line.split("=", 1)
        for line in (DEPLOY / "server.env.example").read_text().splitlines()
        if line and not line.startswith("#")
    )
    for var in SECRET_VARS:
        assert values[var] == "", var


def _request(url: str, token: str | None = None) -> int:
    headers = {} if token is None else {"Authorization": f"Bearer {token}"}
    try:
        with urllib.request.urlopen(urllib.request.Request(url, headers=headers), timeout=5) as r:
            return int(r.status)
    except urllib.error.HTTPError as err:
        return int(err.code)


def test_the_server_never_logs_its_token(tmp_path: Path) -> None:
    flags = accepted_flags("codriver-server")
    assert "--http" in flags
    http = f"127.0.0.1:{free_tcp_port()}"
    argv = [
        "--backend", "vision", "--http", http, "--log-level", "DEBUG",
        "--listen", f"tcp/127.0.0.1:{free_tcp_port()}",
    ]  # fmt: skip
    code = "import sys; from advisor_server.cli import main; sys.exit(main())"
    env = {**os.environ, "CODRIVER_TOKEN": TOKEN}
    log = tmp_path / "server.log"
    with log.open("w") as out:
        server = subprocess.Popen(
            [sys.executable, "-c", code, *argv], stdout=out, stderr=subprocess.STDOUT, env=env
        )
        try:
            ready = _wait_for_ready(server, log)
            assert ready, log.read_text()
            base = f"http://{http}"
            assert _request(base + "/healthz") == 200
            assert _request(base + "/v1/status") == 401
            assert _request(base + "/v1/status", "wrong-token-123") == 401
            assert _request(base + "/v1/status", TOKEN) == 200
            assert _request(f"{base}/v1/status?token={TOKEN}") == 200
        finally:
            server.send_signal(signal.SIGTERM)
            server.wait(timeout=20)
    text = log.read_text()
    assert "advisor ready" in text
    assert TOKEN not in text


def _wait_for_ready(server: subprocess.Popen[bytes], log: Path, timeout_s: float = 30.0) -> bool:
    def ready() -> bool:
        if server.poll() is not None:
            pytest.fail(f"codriver-server exited: {log.read_text()}")
        return "advisor ready" in log.read_text()

    return wait_until(ready, timeout_s=timeout_s, step_s=0.05)
