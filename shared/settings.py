"""Settings declared once: a dataclass field carries its help and unit beside its name, type
and default, and every command line, config file and settings table is built from the fields.

    @dataclass(frozen=True)
    class Drive:
        max_age_s: float = setting(2.0, "an instruction older than this is never used", unit="s")

    add_setting_args(parser, Drive)        # --max-age S: ... (s; default 2)
    Drive(**given_settings(Drive, args))   # the flags given; every other field keeps its default

A field's flag is its name with dashes and without a trailing `_s` (`max_age_s` -> `--max-age`)
unless the declaration names another. A flag not given leaves no attribute on the parsed
namespace, so "not given" is known and the one default stays in the dataclass.
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import types
import typing
from collections.abc import Callable, Collection, Iterator, Mapping
from pathlib import Path
from typing import Any

_SPEC = "codriver_setting"


@dataclasses.dataclass(frozen=True, slots=True)
class Spec:
    help: str
    unit: str = ""
    flag: str = ""  # "": derived from the field name
    none: str = ""  # what a None value means
    metavar: str = ""
    parse: Callable[[str], Any] | None = None  # flag text -> value, when that is not the type
    shown: str = ""  # how the default reads in help and tables, when str() would not do


def setting(
    default: Any,
    help: str,
    *,
    unit: str = "",
    flag: str = "",
    none: str = "",
    metavar: str = "",
    parse: Callable[[str], Any] | None = None,
    shown: str = "",
) -> Any:
    """A dataclass field declared as a setting (use as the field's default)."""
    spec = Spec(help, unit, flag, none, metavar, parse, shown)
    return dataclasses.field(default=default, metadata={_SPEC: spec})


@dataclasses.dataclass(frozen=True, slots=True)
class Declared:
    """One setting of a class: its field, declaration and value type (None stripped)."""

    name: str
    spec: Spec
    kind: Any  # float, int, str, Path, an enum class, or a Literal's tuple of choices
    default: Any

    @property
    def flag(self) -> str:
        return self.spec.flag or "--" + self.name.removesuffix("_s").replace("_", "-")

    @property
    def key(self) -> str:
        """The name a config file may use besides the field's: the flag's, with `_`."""
        return self.flag.removeprefix("--").replace("-", "_")

    @property
    def shown_default(self) -> str:
        if self.spec.shown:
            return self.spec.shown
        if self.default is None:
            return self.spec.none or "none"
        if isinstance(self.default, enum.Enum):
            return str(self.default.value)
        return f"{self.default:g}" if isinstance(self.default, float) else str(self.default)


def declared(cls: type) -> Iterator[Declared]:
    """The settings of dataclass `cls`, in field order (fields without a declaration skipped)."""
    hints = typing.get_type_hints(cls)
    for field in dataclasses.fields(cls):
        spec = field.metadata.get(_SPEC)
        if spec is not None:
            yield Declared(field.name, spec, _value_kind(hints[field.name]), field.default)


def add_setting_args(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    cls: type,
    *,
    exclude: Collection[str] = (),
) -> None:
    """One flag per setting of `cls` (but `exclude`); one not given sets no attribute."""
    for item in declared(cls):
        if item.name in exclude:
            continue
        options: dict[str, Any] = {
            "dest": item.name, "default": argparse.SUPPRESS, "help": _help(item),
        }  # fmt: skip
        if isinstance(item.kind, tuple):
            options["choices"] = item.kind
        elif isinstance(item.kind, type) and issubclass(item.kind, enum.Enum):
            options.update(type=item.kind, choices=list(item.kind))
        else:
            options["type"] = item.spec.parse or item.kind
        options["metavar"] = item.spec.metavar or item.spec.unit.upper() or _flag_word(item)
        parser.add_argument(item.flag, **options)


def given_settings(cls: type, args: argparse.Namespace) -> dict[str, Any]:
    """The settings of `cls` whose flags were given, by field name."""
    return {
        item.name: getattr(args, item.name) for item in declared(cls) if hasattr(args, item.name)
    }


def settings_from_mapping(
    cls: type, values: Mapping[str, Any]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split loose values (a config file: field names or flag names with `_`) into those of
    `cls`, by field name and parsed like their flags, and the rest, as they were."""
    by_key = {}
    for item in declared(cls):
        by_key[item.name] = by_key[item.key] = item
    mine: dict[str, Any] = {}
    rest: dict[str, Any] = {}
    for key, value in values.items():
        found = by_key.get(key)
        if found is None:
            rest[key] = value
        elif isinstance(value, str) and found.spec.parse is not None:
            mine[found.name] = found.spec.parse(value)
        elif isinstance(value, str) and found.kind is Path:
            mine[found.name] = Path(value)
        else:
            mine[found.name] = value
    return mine, rest


def settings_table(cls: type, exclude: Collection[str] = ()) -> str:
    """The settings of `cls` as a Markdown table (flag, default, what it does), for the docs."""
    rows = ["| flag | default | |", "|---|---|---|"]
    for item in declared(cls):
        if item.name not in exclude:
            unit = f" {item.spec.unit}" if item.spec.unit and item.default is not None else ""
            rows.append(f"| `{item.flag}` | {item.shown_default}{unit} | {item.spec.help} |")
    return "\n".join(rows) + "\n"


def _flag_word(item: Declared) -> str | None:
    """A metavar from the flag (`--threads` -> THREADS); None for choices (argparse lists them)."""
    if isinstance(item.kind, tuple) or (
        isinstance(item.kind, type) and issubclass(item.kind, enum.Enum)
    ):
        return None
    return item.flag.removeprefix("--").replace("-", "_").upper()


def _help(item: Declared) -> str:
    unit = f"{item.spec.unit}; " if item.spec.unit else ""
    text = f"{item.spec.help} ({unit}default: {item.shown_default})"
    return text.replace("%", "%%")  # argparse formats help with %


def _value_kind(hint: Any) -> Any:
    """float | None -> float; Literal["a", "b"] -> ("a", "b"); anything else as it is."""
    if typing.get_origin(hint) in (types.UnionType, typing.Union):
        inner = [arg for arg in typing.get_args(hint) if arg is not type(None)]
        if len(inner) != 1:
            raise TypeError(f"a setting may be one type or None, not {hint}")
        hint = inner[0]
    if typing.get_origin(hint) is typing.Literal:
        return typing.get_args(hint)
    if hint is bool:  # type=bool would read "False" as true
        raise TypeError("a setting may not be a bool; declare a Literal of its choices")
    return hint
