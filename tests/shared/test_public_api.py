"""`shared` shows exactly its `__all__`, and imports neither side of the system."""

from __future__ import annotations

import ast
from pathlib import Path

import shared

ROOT = Path(shared.__file__).parent


def test_every_public_name_is_exported_and_nothing_else() -> None:
    public = {name for name in vars(shared) if not name.startswith("_")}
    modules = {path.stem for path in ROOT.glob("*.py")}
    assert public - modules == set(shared.__all__)
    for name in shared.__all__:
        assert hasattr(shared, name), name


def test_shared_imports_no_side() -> None:
    for path in ROOT.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                assert name.split(".")[0] not in {"phone_side", "advisor_server"}, path
