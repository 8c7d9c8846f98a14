"""Install per role: what each extra of the codriver distribution pulls in, followed through
every dependency's own requirements as installed here (the whole closure, not just the names
in pyproject.toml)."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, distribution, requires

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from shared.extras import EXTRA_OF, missing_for

SERVER_AND_LAB = {"fastapi", "uvicorn", "openai", "pybullet", "gymnasium", "matplotlib"}


def closure(extras: set[str]) -> set[str]:
    """Canonical names of everything `pip install -e '.[extras]'` installs."""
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


@pytest.mark.parametrize(("module", "extra"), sorted(EXTRA_OF.items()))
def test_the_extra_a_missing_package_names_brings_it(module: str, extra: str) -> None:
    distribution = {"serial": "pyserial", "PIL": "pillow", "rerun": "rerun-sdk"}.get(module, module)
    assert canonicalize_name(distribution) in closure({extra})


def test_a_command_missing_a_package_says_which_extra_in_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from phone_side.cli import main
    from phone_side.lab.sim import cli as sim_cli

    def without_pybullet(args: object) -> int:
        raise ModuleNotFoundError("No module named 'pybullet'", name="pybullet")

    monkeypatch.setattr(sim_cli, "run", without_pybullet)
    assert main(["sim", "list"]) == 2
    assert capsys.readouterr().out.strip() == (
        "codriver-car sim: error: pybullet is not installed here; it comes with "
        "pip install -e '.[lab]'"
    )


def test_what_an_extra_lacks_is_read_from_the_installed_metadata(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import shared.extras
    from phone_side.cli import main

    assert missing_for("lab") == []  # this machine has everything

    def without_pybullet(name: str) -> object:
        if name == "pybullet":
            raise PackageNotFoundError(name)
        return distribution(name)

    monkeypatch.setattr(shared.extras, "distribution", without_pybullet)
    assert missing_for("lab") == ["pybullet"] and missing_for("car") == []
    assert main(["demo"]) == 2  # refused before any advisor process starts
    assert "lacks pybullet: pip install -e '.[lab]'" in capsys.readouterr().out


def test_the_refusal_names_the_command_even_one_with_a_command_flag(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from phone_side.cli import main

    monkeypatch.setattr("phone_side.cli.missing_for", lambda extra: ["pybullet"])
    assert main(["eval", "--scenario", "zigzag", "--advisor", "fixed", "--command", "LEFT"]) == 2
    assert capsys.readouterr().out.startswith("codriver-car eval: error: it is a lab command")
