"""Which extra of the codriver distribution brings a package, so that a command a user's
install cannot run says, in one line, what to install (tests/deploy/test_extras.py checks the
table against pyproject.toml)."""

from __future__ import annotations

import re
from importlib.metadata import PackageNotFoundError, distribution, requires

_REQUIREMENT = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)(?:\[([^\]]*)\])?")
_EXTRA_MARKER = re.compile(r"""extra\s*==\s*["']([^"']+)["']""")

# Import name -> the extra that brings it.
EXTRA_OF = {
    "torch": "car",
    "serial": "car",
    "mcap": "car",
    "onnxruntime": "car-onnx",
    "fastapi": "server",
    "uvicorn": "server",
    "openai": "server",
    "transformers": "transformers",
    "pybullet": "lab",
    "gymnasium": "lab",
    "matplotlib": "lab",
    "PIL": "lab",
    "tqdm": "lab",
    "onnx": "lab",
    "pyarrow": "lab",
    "av": "lab",
    "rerun": "rerun",
}


def missing_extra(err: ModuleNotFoundError) -> str | None:
    """One line naming the extra to install for a missing package of ours, else None."""
    module = (err.name or "").split(".")[0]
    extra = EXTRA_OF.get(module)
    if extra is None:
        return None
    return f"{module} is not installed here; it comes with pip install -e '.[{extra}]'"


def missing_for(extra: str) -> list[str]:
    """The distributions `pip install -e '.[extra]'` names (its own and those of the
    extras it includes) that this machine lacks, read from the installed codriver's metadata;
    empty where codriver runs uninstalled."""
    try:
        lines = requires("codriver") or []
    except PackageNotFoundError:
        return []
    by_extra: dict[str, list[tuple[str, list[str]]]] = {}
    for line in lines:
        match = _REQUIREMENT.match(line.strip())
        marker = _EXTRA_MARKER.search(line)
        if match is not None and marker is not None:
            extras = [e.strip() for e in (match.group(2) or "").split(",") if e.strip()]
            by_extra.setdefault(marker.group(1), []).append((match.group(1), extras))
    missing: list[str] = []
    todo, seen = [extra], set()
    while todo:
        current = todo.pop()
        seen.add(current)
        for name, extras in by_extra.get(current, []):
            if name == "codriver":
                todo.extend(e for e in extras if e not in seen)
                continue
            try:
                distribution(name)
            except PackageNotFoundError:
                missing.append(name)
    return sorted(set(missing))
