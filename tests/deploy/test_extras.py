"""Install per role: what each extra of the codriver distribution pulls in, followed through
every dependency's own requirements as installed here (the whole closure, not just the names
in pyproject.toml)."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, requires

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

SERVER_AND_LAB = {"fastapi", "uvicorn", "openai", "pybullet", "gymnasium", "matplotlib"}


def closure(extras: set[str]) -> set[str]:
    """Canonical names of everything `pip install 'codriver[extras]'` installs."""
    seen: set[str] = set()
    todo = [("codriver", frozenset(extras))]
    expanded: set[tuple[str, frozenset[str]]] = set()
    while todo:
        name, wanted = todo.pop()
        if (name, wanted) in expanded:
            continue
        expanded.add((name, wanted))
        seen.add(name)
        try:
            lines = requires(name) or []
        except PackageNotFoundError:  # an optional dependency this machine does not have
            continue
        for line in lines:
            requirement = Requirement(line)
            marker = requirement.marker
            if marker is not None and not any(
                marker.evaluate({"extra": extra}) for extra in wanted or {""}
            ):
                continue
            todo.append((canonicalize_name(requirement.name), frozenset(requirement.extras)))
    return seen - {"codriver"}


def test_the_car_pulls_nothing_of_the_server_or_the_lab() -> None:
    car = closure({"car"})
    assert {"torch", "pyserial", "eclipse-zenoh", "opencv-python-headless"} <= car
    assert not car & SERVER_AND_LAB


def test_a_car_on_onnx_runtime_needs_no_torch() -> None:
    car = closure({"car-onnx"})
    assert "onnxruntime" in car
    assert not car & (SERVER_AND_LAB | {"torch"})


def test_the_server_pulls_no_simulator_plots_or_torch() -> None:
    server = closure({"server"})
    assert {"fastapi", "uvicorn", "openai"} <= server
    assert not server & {"pybullet", "gymnasium", "matplotlib", "torch"}


@pytest.mark.parametrize("package", ["pybullet", "matplotlib", "torch", "fastapi", "onnx"])
def test_the_lab_brings_the_simulator_plots_training_and_the_server(package: str) -> None:
    assert package in closure({"lab"})
