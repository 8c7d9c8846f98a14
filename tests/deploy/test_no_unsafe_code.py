"""Nothing in the packages deserialises with pickle (or its kin) or evaluates input.

An AST walk, not a grep: `model.eval()` (a torch method) is fine, a bare `eval(` call is not,
and words in comments or docstrings do not count.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.deploy.conftest import REPO

PACKAGES = ("shared", "phone_side", "advisor_server")
# Modules whose loaders run code from the data they read.
UNSAFE_MODULES = {
    "pickle",
    "cPickle",
    "_pickle",
    "dill",
    "cloudpickle",
    "marshal",
    "shelve",
    "joblib",
}
UNSAFE_BUILTINS = {"eval", "exec", "compile", "__import__"}


def _problems(tree: ast.AST) -> list[str]:
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import | ast.ImportFrom):
            names = [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            names += [alias.name for alias in node.names] if isinstance(node, ast.Import) else []
            found += [f"imports {n}" for n in names if n.split(".")[0] in UNSAFE_MODULES]
        elif isinstance(node, ast.Call):
            found += _call_problems(node)
    return found


def _call_problems(call: ast.Call) -> list[str]:
    func = call.func
    if isinstance(func, ast.Name) and func.id in UNSAFE_BUILTINS:
        return [f"calls {func.id}()"]
    if not isinstance(func, ast.Attribute):
        return []
    flags = {kw.arg: kw.value for kw in call.keywords}

    def is_true(name: str) -> bool:
        value = flags.get(name)
        return isinstance(value, ast.Constant) and value.value is True

    # torch.load unpickles unless told not to, and before torch 2.6 (pyproject allows 2.3) that
    # was its default: it must say weights_only=True.
    if func.attr == "load" and isinstance(func.value, ast.Name) and func.value.id == "torch":
        return [] if is_true("weights_only") else ["torch.load without weights_only=True"]
    if func.attr == "load" and is_true("allow_pickle"):  # numpy.load(..., allow_pickle=True)
        return ["numpy.load with allow_pickle=True"]
    if func.attr in ("unsafe_load", "full_load", "read_pickle"):
        return [f"calls .{func.attr}()"]
    if func.attr == "load" and "Loader" in flags:  # yaml.load(..., Loader=...) not SafeLoader
        loader = flags["Loader"]
        if not (isinstance(loader, ast.Attribute) and loader.attr in ("SafeLoader", "CSafeLoader")):
            return ["yaml.load with an unsafe Loader"]
    return []


def _sources() -> list[Path]:
    return sorted(path for package in PACKAGES for path in (REPO / package).rglob("*.py"))


def test_the_packages_have_sources() -> None:
    assert len(_sources()) > 10


@pytest.mark.parametrize(
    "source",
    [
        "import pickle",
        "from pickle import loads",
        "x = eval(text)",
        "exec(code)",
        "torch.load(path, weights_only=False)",
        "torch.load(path)",
        "numpy.load(path, allow_pickle=True)",
        "yaml.load(text, Loader=yaml.Loader)",
    ],
)
def test_the_checker_catches(source: str) -> None:
    assert _problems(ast.parse(source))


def test_the_checker_lets_safe_code_pass() -> None:
    safe = "model.eval()\ntorch.load(p, weights_only=True)\nyaml.safe_load(t)\n# eval(x)\n"
    assert _problems(ast.parse(safe)) == []


def test_nothing_deserialises_with_pickle_or_evaluates_input() -> None:
    problems = [
        f"{path.relative_to(REPO)}: {problem}"
        for path in _sources()
        for problem in _problems(ast.parse(path.read_text(), filename=str(path)))
    ]
    assert problems == []
