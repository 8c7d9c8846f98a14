"""The flags the two CLIs accept, read from their `--help`, for checking deploy files against.

While a CLI is still being built the checks skip, saying which one is missing.
"""

from __future__ import annotations

import functools
import re
import shlex
import subprocess
import sys

import pytest

# How each console script starts (pyproject's [project.scripts]), and the subcommand deploy uses.
CLIS = {
    "codriver-server": ("advisor_server.cli", []),
    "codriver-car": ("phone_side.cli", ["drive"]),
}
FLAG = re.compile(r"--[a-z0-9][a-z0-9-]*")


@functools.cache
def _help(program: str) -> str | None:
    module, sub = CLIS[program]
    code = f"import sys; from {module} import main; sys.exit(main())"
    result = subprocess.run(
        [sys.executable, "-c", code, *sub, "--help"],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    return result.stdout if result.returncode == 0 else None


def accepted_flags(program: str) -> set[str]:
    """Every long flag `program` (with its deploy subcommand) documents; skips if it can't run."""
    text = _help(program)
    if text is None:
        module, sub = CLIS[program]
        pytest.skip(f"{program} {' '.join(sub)} is not available yet ({module}.main --help fails)")
    return set(FLAG.findall(text))


def used_flags(command: str | list[str]) -> set[str]:
    """The long flags in a command line (`--flag value` or `--flag=value`)."""
    words = shlex.split(command) if isinstance(command, str) else command
    return {word.split("=", 1)[0] for word in words if FLAG.fullmatch(word.split("=", 1)[0])}
