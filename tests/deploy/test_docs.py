"""docs/deploy.md: every shell block says how it is exercised, its codriver commands use only
flags the CLIs accept, and the certificate and router-config commands run as written."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import zenoh

from tests.deploy.cli_flags import accepted_flags, used_flags
from tests.deploy.conftest import REPO

DOC = REPO / "docs" / "deploy.md"
SEPARATORS = ("&", "&&", "|", ";")
MARKERS = ("# tested by tests/deploy/", "# flags checked by tests/deploy/", "# needs hardware: ")


def _blocks() -> list[list[str]]:
    return [
        block.strip("\n").splitlines()
        for block in re.findall(r"```sh\n(.*?)```", DOC.read_text(), re.S)
    ]


def _commands(program: str) -> list[list[str]]:
    """Each command line that runs `program`, cut at `&`, `&&`, `|` and comments."""
    found = []
    for block in _blocks():
        for line in block[1:]:
            words = shlex.split(line, comments=True)
            for start, word in enumerate(words):
                at_command = start == 0 or words[start - 1] in (*SEPARATORS, "sudo")
                if word == program and at_command:
                    rest = [i for i, w in enumerate(words[start:], start) if w in SEPARATORS]
                    found.append(words[start : rest[0] if rest else len(words)])
    return found


def test_every_block_says_how_it_is_exercised() -> None:
    blocks = _blocks()
    assert len(blocks) >= 6
    for block in blocks:
        marker = block[0]
        assert marker.startswith(MARKERS), marker
        for test_file in re.findall(r"tests/deploy/\w+\.py", marker):
            assert (REPO / test_file).is_file(), test_file


def test_server_commands_use_real_flags() -> None:
    commands = _commands("codriver-server")
    assert len(commands) >= 2
    for words in commands:
        assert used_flags(words) <= accepted_flags("codriver-server"), words


def test_car_commands_use_real_flags() -> None:
    commands = _commands("codriver-car")
    assert len(commands) >= 2
    for words in commands:
        assert words[1] == "drive"
        assert used_flags(words) <= accepted_flags("codriver-car"), words


def test_the_certificate_commands_run_as_written(tmp_path: Path) -> None:
    commands = _commands("deploy/make-certs.sh")
    assert len(commands) == 2
    for words in commands:
        result = subprocess.run(
            ["bash", str(REPO / words[0]), *words[1:]],
            cwd=tmp_path, capture_output=True, text=True, timeout=60, check=False,
        )  # fmt: skip
        assert result.returncode == 0, result.stderr
    made = {path.name for path in (tmp_path / "deploy" / "certs").glob("*.pem")}
    assert made == {
        f"{name}.pem" for name in ("ca", "router", "advisor", "operator", "car-01", "car-02")
    }


def test_the_router_config_command_runs_as_written(tmp_path: Path) -> None:
    (words,) = [w for w in _commands("python3") if w[1] == "deploy/make-router-config.py"]
    line = next(line for block in _blocks() for line in block if line.startswith("python3 deploy/"))
    target = line.split(">", 1)[1].strip()
    result = subprocess.run(
        [sys.executable, str(REPO / words[1]), *words[2 : words.index(">")]],
        capture_output=True, text=True, timeout=30, check=True,
    )  # fmt: skip
    # Exactly the shipped file: the docs' command is the one that made it.
    assert result.stdout == (REPO / target).read_text()
    config = tmp_path / "router.json5"
    config.write_text(result.stdout)
    assert json.loads(zenoh.Config.from_file(str(config)).get_json("access_control/enabled"))
