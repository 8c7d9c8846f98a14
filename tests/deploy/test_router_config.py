"""The zenoh json5 files load in zenoh itself (which rejects unknown keys, message kinds and
fields), and the shipped fleet config is exactly what the generator makes."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import ModuleType

import pytest
import zenoh

from tests.deploy.conftest import DEPLOY

ZENOH_FILES = sorted((DEPLOY / "zenoh").glob("*.json5"))


def _generator() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "make_router_config", DEPLOY / "make-router-config.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _json(path: Path, key: str) -> object:
    return json.loads(zenoh.Config.from_file(str(path)).get_json(key))


def test_there_are_plain_tls_and_mtls_configs_for_each_role() -> None:
    names = {path.name for path in ZENOH_FILES}
    for role in ("router", "server", "car"):
        assert {f"{role}.json5", f"{role}-tls.json5", f"{role}-mtls.json5"} <= names


@pytest.mark.parametrize("path", ZENOH_FILES, ids=lambda p: p.name)
def test_every_config_loads_in_zenoh(path: Path) -> None:
    assert _json(path, "scouting/multicast/enabled") is False
    assert _json(path, "mode") in ("router", "client", "peer")


def test_the_shipped_fleet_config_is_the_generators_output() -> None:
    shipped = (DEPLOY / "zenoh" / "router-mtls.json5").read_text()
    header = shipped.splitlines()[0]
    argv = header.split("make-router-config.py", 1)[1].split()
    assert _generator().render(argv) == shipped


def test_cars_are_peers_that_only_reach_the_router() -> None:
    for name in ("car.json5", "car-tls.json5", "car-mtls.json5"):
        path = DEPLOY / "zenoh" / name
        assert _json(path, "mode") == "peer"
        assert _json(path, "listen/endpoints") == []
        assert _json(path, "scouting/gossip/enabled") is False


def test_each_identity_is_allowed_only_its_own_keys() -> None:
    acl = _generator().access_control("codriver", ["car-01", "car-02"], "advisor", "operator")
    rules = {rule["id"]: rule for rule in acl["rules"]}
    subjects = {subject["id"] for subject in acl["subjects"]}
    assert acl["default_permission"] == "deny"
    by_subject = {}
    for policy in acl["policies"]:
        assert set(policy["subjects"]) <= subjects and set(policy["rules"]) <= set(rules)
        (subject,) = policy["subjects"]
        by_subject[subject] = [rules[rule_id] for rule_id in policy["rules"]]

    def keys(subject: str, flow: str, message: str) -> set[str]:
        return {
            key
            for rule in by_subject[subject]
            if rule["flows"] == [flow] and message in rule["messages"]
            for key in rule["key_exprs"]
        }

    assert keys("car-01", "ingress", "put") == {
        "codriver/car-01/frame",
        "codriver/car-01/telemetry",
    }
    assert keys("car-01", "ingress", "declare_subscriber") == {
        "codriver/car-01/instruction",
        "codriver/car-01/control",
    }
    assert keys("advisor", "ingress", "put") == {"codriver/*/instruction"}
    assert keys("operator", "ingress", "put") == {"codriver/*/control"}
    assert all(rule["permission"] == "allow" for rule in rules.values())


@pytest.mark.parametrize(
    "argv",
    [
        ["--vehicle", "car/1"],
        ["--vehicle", "advisor"],
        ["--vehicle", "a", "--vehicle", "a"],
        ["--vehicle", "a", "--prefix", "codriver/*"],
    ],
)
def test_the_generator_refuses_bad_names(argv: list[str]) -> None:
    with pytest.raises(SystemExit):
        _generator().parse_args(argv)
