"""The layout's rules (docs/architecture.md), read from every import in the source, those
inside functions included: who may import whom, and no import circles."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("shared", "phone_side", "advisor_server")
# Importer prefix -> module prefixes it must never import.
FORBIDDEN = {
    "shared": ("phone_side", "advisor_server"),
    "phone_side": ("advisor_server",),
    "advisor_server": ("phone_side",),
    "phone_side.car": ("phone_side.lab", "phone_side.cli"),
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, module: str) -> set[str]:
    """Every module `path` imports, resolved to names in our packages."""
    found: set[str] = set()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{anchor}.{base}".rstrip(".")
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
    return {name for name in found if name.split(".")[0] in PACKAGES}


def _graph() -> dict[str, set[str]]:
    paths = [p for package in PACKAGES for p in (REPO / package).rglob("*.py")]
    modules = {_module_name(p): p for p in paths}
    return {
        name: {target for target in _imports(path, name) if target in modules and target != name}
        for name, path in modules.items()
    }


GRAPH = _graph()


@pytest.mark.parametrize("importer", sorted(FORBIDDEN))
def test_no_module_imports_what_its_side_must_not(importer: str) -> None:
    for module, targets in GRAPH.items():
        if module == importer or module.startswith(importer + "."):
            bad = {
                t for t in targets for f in FORBIDDEN[importer] if t == f or t.startswith(f + ".")
            }
            assert not bad, f"{module} imports {sorted(bad)}"


def test_there_are_no_import_circles() -> None:
    """Tarjan's strongly connected components: a component of two or more is a circle."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in GRAPH[node]:
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for node in sorted(GRAPH):
        if node not in index:
            visit(node)
    assert not circles, circles


def test_the_graph_sees_the_imports_it_checks() -> None:
    assert "advisor_server.http_app" in GRAPH["advisor_server.service"]
    assert "phone_side.car.settings" in GRAPH["phone_side.lab.evaluation.settings"]


def test_tests_do_not_import_benchmarks_and_benchmarks_do_not_patch_the_path() -> None:
    for path in (REPO / "tests").rglob("*.py"):
        assert not any(name.split(".")[0] == "bench" for name in _all_imports(path)), path
    for path in (REPO / "bench").glob("*.py"):
        assert "sys.path" not in path.read_text(), f"{path}: run it as python -m bench.<name>"


def _all_imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
    return names


IGNORE = "# type" + ": ignore"  # spelled in two, so this file holds no such comment itself


def test_every_type_ignore_says_why_on_its_own_line() -> None:
    reasoned = re.compile(re.escape(IGNORE) + r"\[[a-z, -]+\]\s+#\s*\S")
    for package in (*PACKAGES, "bench", "tests"):
        for path in (REPO / package).rglob("*.py"):
            for number, line in enumerate(path.read_text().splitlines(), start=1):
                if IGNORE in line:
                    assert reasoned.search(line), f"{path}:{number}: say why, on the same line"
