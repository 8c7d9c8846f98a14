"""Settings declared once: flags, help, config keys and tables all come from the fields."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import pytest

from shared import (
    Command,
    add_setting_args,
    declared,
    given_settings,
    setting,
    settings_from_mapping,
    settings_table,
)


def _pair(text: str) -> tuple[str, int]:
    host, port = text.split(":")
    return host, int(port)


@dataclass(frozen=True)
class Example:
    max_age_s: float = setting(2.0, "how old advice may be", unit="s")
    rate_hz: float = setting(30.0, "loop rate", unit="Hz", flag="--rate")
    cap: float | None = setting(None, "a cap", none="off")
    mode: Literal["fast", "slow"] = setting("fast", "how to go")
    label: Command = setting(Command.MIDDLE, "a command")
    folder: Path | None = setting(None, "a folder", metavar="DIR")
    address: tuple[str, int] = setting(("a", 1), "host and port", parse=_pair, shown="a:1")
    plain: int = 3  # not a setting: no flag


def _parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_setting_args(parser, Example, exclude=("folder",))
    return parser.parse_args(list(argv))


def test_flags_come_from_the_names_and_only_given_ones_are_set() -> None:
    args = _parse("--max-age", "1.5", "--rate", "10", "--mode", "slow", "--label", "LEFT")
    given = given_settings(Example, args)
    assert given == {"max_age_s": 1.5, "rate_hz": 10.0, "mode": "slow", "label": Command.LEFT}
    assert Example(**given).cap is None  # not given: the one default, in the dataclass
    assert given_settings(Example, _parse()) == {}
    assert given_settings(Example, _parse("--address", "h:9")) == {"address": ("h", 9)}


def test_bad_values_and_excluded_flags_are_refused() -> None:
    for argv in (["--mode", "medium"], ["--max-age", "soon"], ["--folder", "x"], ["--plain", "1"]):
        with pytest.raises(SystemExit):
            _parse(*argv)


def test_help_carries_unit_and_default() -> None:
    parser = argparse.ArgumentParser()
    add_setting_args(parser, Example)
    text = " ".join(parser.format_help().split())
    assert "how old advice may be (s; default: 2)" in text
    assert "a cap (default: off)" in text and "host and port (default: a:1)" in text


def test_config_keys_are_field_or_flag_names_parsed_like_flags() -> None:
    mine, rest = settings_from_mapping(
        Example, {"max_age": 3, "rate": 5, "folder": "runs", "address": "h:2", "other": 1}
    )
    assert mine == {"max_age_s": 3, "rate_hz": 5, "folder": Path("runs"), "address": ("h", 2)}
    assert rest == {"other": 1}


def test_the_table_lists_every_setting_with_its_default() -> None:
    table = settings_table(Example, exclude=("label",))
    assert "| `--max-age` | 2 s | how old advice may be |" in table
    assert "| `--cap` | off | a cap |" in table and "--label" not in table
    assert [item.name for item in declared(Example)][-1] == "address"


def test_a_setting_is_one_type_or_none() -> None:
    @dataclass
    class Bad:
        value: int | str = setting(1, "two types")

    with pytest.raises(TypeError, match="one type"):
        list(declared(Bad))
