"""The systemd units: restart on failure, a dedicated user, settings from an environment file
whose template names every variable the command uses, and only flags the CLIs accept."""

from __future__ import annotations

import configparser
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from tests.deploy.cli_flags import accepted_flags, used_flags
from tests.deploy.conftest import DEPLOY

UNITS = {
    "codriver-server.service": ("codriver-server", "server.env.example"),
    "codriver-car.service": ("codriver-car", "car.env.example"),
}


class _UnitParser(configparser.ConfigParser):
    def optionxform(self, optionstr: str) -> str:
        return optionstr  # systemd keys are case-sensitive


def _service(unit: str) -> configparser.SectionProxy:
    parser = _UnitParser(interpolation=None, strict=False)
    parser.read_string((DEPLOY / "systemd" / unit).read_text())
    return parser["Service"]


def _exec_start(unit: str) -> list[str]:
    return _service(unit)["ExecStart"].replace("\\\n", " ").split()


@pytest.mark.parametrize("unit", UNITS)
def test_units_restart_as_a_dedicated_user_with_an_env_file(unit: str) -> None:
    service = _service(unit)
    assert service["Restart"] == "on-failure"
    assert service["User"] == service["Group"] == "codriver"
    assert service["EnvironmentFile"].startswith("/etc/codriver/")
    assert service["NoNewPrivileges"] == "yes"


@pytest.mark.parametrize("unit", UNITS)
def test_every_variable_used_is_in_the_env_template(unit: str) -> None:
    program, template = UNITS[unit]
    command = _exec_start(unit)
    assert Path(command[0]).name == program
    names = set(re.findall(r"^([A-Z_]+)=", (DEPLOY / template).read_text(), re.MULTILINE))
    assert set(re.findall(r"\$\{([A-Z_]+)\}", " ".join(command))) <= names


@pytest.mark.parametrize("unit", UNITS)
def test_units_use_only_flags_the_cli_accepts(unit: str) -> None:
    program, _ = UNITS[unit]
    command = _exec_start(unit)
    used = used_flags(command)
    assert "--zenoh-config" in used and "--mode" in used  # the file alone cannot set the mode
    assert used <= accepted_flags(program)
    config = command[command.index("--zenoh-config") + 1]
    shipped = "server.json5" if program == "codriver-server" else "car.json5"
    assert Path(config).name == shipped and (DEPLOY / "zenoh" / shipped).is_file()


def test_systemd_accepts_the_units(tmp_path: Path) -> None:
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze is not installed")
    for unit in UNITS:
        shutil.copy(DEPLOY / "systemd" / unit, tmp_path / unit)
    result = subprocess.run(
        ["systemd-analyze", "verify", *(str(tmp_path / unit) for unit in UNITS)],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    # The programs are installed on the target only; anything else (unknown keys, bad values)
    # is a mistake in the unit.
    problems = [
        line
        for line in (result.stdout + result.stderr).splitlines()
        if line.strip() and "is not executable: No such file or directory" not in line
    ]
    assert problems == []
