"""Every codriver command the documents show uses flags and subcommands that exist: each
`codriver-car ...` and `codriver-server ...` in a code block or an inline code span of the
README and docs/*.md is parsed against the real argument parsers."""

from __future__ import annotations

import argparse
import re
import shlex
from pathlib import Path

import pytest

from advisor_server.cli import build_parser as server_parser
from phone_side.cli import build_parser as car_parser

REPO = Path(__file__).resolve().parent.parent
DOCUMENTS = sorted([REPO / "README.md", *(REPO / "docs").glob("*.md")])
PROGRAMS = {"codriver-car": car_parser, "codriver-server": server_parser}
SEPARATORS = {"|", "||", "&&", "&", ";", ">", "2>&1"}
FLAG = re.compile(r"--[a-z0-9][a-z0-9-]*")


def _snippets(text: str) -> list[str]:
    """Command lines: fenced blocks (continuations joined) and inline code spans."""
    lines = []
    for block in re.findall(r"```[a-z]*\n(.*?)```", text, re.S):
        lines += block.replace("\\\n", " ").splitlines()
    outside = re.sub(r"```.*?```", "", text, flags=re.S)
    lines += re.findall(r"`([^`\n]+)`", outside)
    return lines


def _commands(line: str) -> list[tuple[str, list[str]]]:
    """(program, its words up to a separator or a comment) for each codriver command."""
    try:
        words = shlex.split(line, comments=True)
    except ValueError:  # prose inside a code span, not a shell line
        return []
    found = []
    for start, word in enumerate(words):
        if word in PROGRAMS:
            rest = words[start + 1 :]
            cut = next((i for i, w in enumerate(rest) if w in SEPARATORS), len(rest))
            found.append((word, rest[:cut]))
    return found


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _check(program: str, words: list[str]) -> list[str]:
    """What in `words` the parser does not know: unknown subcommands and flags."""
    parser = PROGRAMS[program]()
    path = [program]
    for word in words:
        if word.startswith("-"):
            break
        choices = _subparsers(parser)
        if not choices:
            break
        if word not in choices:
            return [f"{' '.join(path)}: no subcommand {word!r}"]
        parser, path = choices[word], [*path, word]
    known = {option for action in parser._actions for option in action.option_strings}
    known |= {option for action in PROGRAMS[program]()._actions for option in action.option_strings}
    used = {w.split("=", 1)[0] for w in words if FLAG.fullmatch(w.split("=", 1)[0])}
    return [f"{' '.join(path)}: no flag {flag}" for flag in sorted(used - known)]


def _all_commands() -> list[tuple[str, str, list[str]]]:
    return [
        (doc.name, program, words)
        for doc in DOCUMENTS
        for line in _snippets(doc.read_text(encoding="utf-8"))
        for program, words in _commands(line)
    ]


def test_the_documents_show_many_commands() -> None:
    commands = _all_commands()
    assert len(commands) >= 40
    assert {program for _, program, _ in commands} == set(PROGRAMS)


@pytest.mark.parametrize("document", [doc.name for doc in DOCUMENTS])
def test_every_flag_a_document_shows_exists(document: str) -> None:
    problems = [
        f"{name}: {problem}  [{program} {' '.join(words)}]"
        for name, program, words in _all_commands()
        if name == document
        for problem in _check(program, words)
    ]
    assert problems == []
