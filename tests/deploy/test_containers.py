"""deploy/compose.yaml and deploy/Dockerfile, checked statically: no Docker daemon and no GPU
here. Ports, images, commands, health checks and mounted paths must agree with each other, with
the zenoh configs and with the CLIs' flags."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import pytest
import yaml
import zenoh

from tests.deploy.cli_flags import accepted_flags, used_flags
from tests.deploy.conftest import DEPLOY, REPO

# Made by the user following docs/deploy.md, never committed.
USER_MADE = {"certs", "server.env"}


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    loaded: dict[str, Any] = yaml.safe_load((DEPLOY / "compose.yaml").read_text())
    return loaded


def _option(command: list[str], flag: str) -> str:
    (value,) = [word.split("=", 1)[1] for word in command if word.startswith(flag + "=")]
    return value


def test_services_images_and_health_checks(compose: dict[str, Any]) -> None:
    services = compose["services"]
    assert services["router"]["image"].startswith("eclipse/zenoh:")
    assert services["vlm"]["image"].startswith("vllm/vllm-openai:")
    assert services["advisor"]["build"]["dockerfile"] == "deploy/Dockerfile"
    for name, service in services.items():
        assert service["healthcheck"]["test"][0] in ("CMD", "CMD-SHELL"), name
        assert service["restart"] == "unless-stopped", name
    assert services["advisor"]["depends_on"] == {
        "router": {"condition": "service_healthy"},
        "vlm": {"condition": "service_healthy"},
    }


def test_the_router_listens_where_the_advisor_connects(compose: dict[str, Any]) -> None:
    router = compose["services"]["router"]
    mounts = dict(volume.split(":")[1::-1] for volume in router["volumes"])
    config_path = router["command"][router["command"].index("-c") + 1]
    router_file = DEPLOY / mounts[config_path].removeprefix("./")
    listen = json.loads(zenoh.Config.from_file(str(router_file)).get_json("listen/endpoints"))
    assert listen == ["tls/[::]:7447"]
    assert "7447:7447/tcp" in router["ports"]
    # The router's certificates are mounted where its config looks for them.
    tls = json.loads(zenoh.Config.from_file(str(router_file)).get_json("transport/link/tls"))
    assert mounts["/etc/codriver/tls"] == "./certs"
    assert tls["listen_certificate"] == "/etc/codriver/tls/router.pem"

    advisor = compose["services"]["advisor"]
    server_mounts = dict(volume.split(":")[1::-1] for volume in advisor["volumes"])
    server_file = DEPLOY / server_mounts[_option(advisor["command"], "--zenoh-config")][2:]
    connect = json.loads(zenoh.Config.from_file(str(server_file)).get_json("connect/endpoints"))
    assert connect == ["tls/router:7447"]  # the service name, which router.pem names as a SAN
    server_tls = json.loads(zenoh.Config.from_file(str(server_file)).get_json("transport/link/tls"))
    for key in ("root_ca_certificate", "connect_certificate", "connect_private_key"):
        assert server_tls[key] in server_mounts, key


def test_the_advisor_reaches_vllm_on_its_own_port(compose: dict[str, Any]) -> None:
    vlm, advisor = compose["services"]["vlm"], compose["services"]["advisor"]
    base_url = urlparse(_option(advisor["command"], "--base-url"))
    assert (base_url.hostname, base_url.path) == ("vlm", "/v1")
    assert f"--port={base_url.port}" in vlm["command"]
    assert base_url.port != 8000  # codriver-server's own HTTP port
    assert f":{base_url.port}/health" in " ".join(vlm["healthcheck"]["test"])
    served = [w.split("=", 1)[1] for w in vlm["command"] if w.startswith("--served-model-name=")]
    assert served == [_option(advisor["command"], "--model")]
    http_port = _option(advisor["command"], "--http").rsplit(":", 1)[1]
    assert f"{http_port}:{http_port}" in advisor["ports"]
    assert f":{http_port}/healthz" in " ".join(advisor["healthcheck"]["test"])


def test_mounted_and_built_paths_exist(compose: dict[str, Any]) -> None:
    for service in compose["services"].values():
        for volume in service.get("volumes", []):
            source = volume.split(":")[0]
            if not source.startswith("."):
                continue  # a named volume
            assert Path(source).parts[0] in USER_MADE or (DEPLOY / source).exists(), source
    assert (DEPLOY / compose["services"]["advisor"]["build"]["context"]).resolve() == REPO
    assert (DEPLOY / "server.env.example").is_file()


def test_the_advisor_command_uses_only_real_server_flags(compose: dict[str, Any]) -> None:
    command = compose["services"]["advisor"]["command"]
    assert not {"--token", "--api-key"} & used_flags(command)  # secrets come from server.env
    assert used_flags(command) <= accepted_flags("codriver-server")


def test_the_dockerfile_builds_the_server_on_cuda() -> None:
    lines = [line.strip() for line in (DEPLOY / "Dockerfile").read_text().splitlines()]
    (base,) = [line for line in lines if line.startswith("FROM ")]
    assert base.startswith("FROM nvidia/cuda:") and "runtime" in base
    for line in lines:
        if line.startswith("COPY "):
            for source in line.split()[1:-1]:
                assert (REPO / source).exists(), source
    assert "USER codriver" in lines
    assert 'ENTRYPOINT ["/opt/codriver/bin/codriver-server"]' in lines
    assert "EXPOSE 8000" in lines
    assert any("127.0.0.1:8000/healthz" in line for line in lines)
