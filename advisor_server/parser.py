"""A strict reading of a model's free-text answer: one clear direction, or none with a reason.

The paper's answers (appendix tables) show what to expect: markdown bold, "the left side",
the prompt's own "LEFT, MIDDLE, or RIGHT" echoed back, a step 4 that contradicts step 5, "not
possible to determine". The rules, in order:

1. A JSON object with a `direction` (constrained output) is read exactly.
2. The decisive segment is the text after the last final-answer marker ("answer:", "the
   output is:", "direction:"), else the last sentence that names a direction.
3. In it, a direction preceded by a negation ("do not go left", "rather than the right") does
   not count; exactly one distinct remaining direction is the answer, two are `ambiguous`.
4. A refusal ("not possible", "cannot determine", "not sure") in or after the decisive segment
   voids the answer.
"""

from __future__ import annotations

import dataclasses
import json
import re

from shared import Command

MAX_PARSE_CHARS = 100_000  # the tail is kept: answers come last

_DIRECTION = re.compile(r"\b(left|right|middle|straight|center|centre)\b", re.IGNORECASE)
_WORD = r"(?:left|right|middle|straight|center|centre)"
_SEP = r"(?:\s*(?:,|/|\bor\b|\band\b))+\s*"
# The prompt's options echoed back ("as LEFT, MIDDLE, or RIGHT"): names no choice.
_ALL_THREE = re.compile(rf"\b{_WORD}{_SEP}{_WORD}{_SEP}{_WORD}\b", re.IGNORECASE)
_MARKDOWN = re.compile(r"\*\*|__|[*`#]")
_SENTENCE_END = re.compile(r"(?<=[.!?;])\s+|\n+")
_MARKER = re.compile(
    r"\b(?:final answer|answer|output|direction|decision|choice)\b\s*[\"']?\s*"
    r"(?::|=|\bis\b|\bwould be\b|\bshould be\b|\bwill be\b)\s*:?",
    re.IGNORECASE,
)
_NEGATION = re.compile(
    r"\b(?:not|no|never|don't|dont|do not|doesn't|avoid|avoiding|instead of|rather than|"
    r"cannot|can't|shouldn't|without|except|nor)\b",
    re.IGNORECASE,
)
_NEGATED_AFTER = re.compile(
    r"^\W*(?:side\s+)?(?:is|are)\s+(?:not\b|blocked|obstructed|closed|too narrow)|^\W*isn't",
    re.IGNORECASE,
)
_NOT_A_DIRECTION = re.compile(
    r"\bright\s+(?:now|away|here|there)\b|\ball right\b|\bthat's right\b", re.IGNORECASE
)
_REFUSAL = re.compile(
    r"not possible|impossible|\b(?:cannot|can't|can not|unable to)\s+(?:be\s+)?"
    r"(?:determine|determined|tell|say|decide|know)|not sure|unclear|uncertain|"
    r"hard to say|i'm sorry|i am sorry|without more information|insufficient information",
    re.IGNORECASE,
)
_NEGATION_WINDOW_WORDS = 4


@dataclasses.dataclass(frozen=True, slots=True)
class ParsedAnswer:
    command: Command | None
    reason: str | None = None  # empty | refusal | ambiguous | negated | no_direction | bad_json


def parse_answer(text: str | None) -> ParsedAnswer:
    """One command or None with a reason; never raises."""
    if text is None or not text.strip():
        return ParsedAnswer(None, "empty")
    text = text[-MAX_PARSE_CHARS:]
    as_json = _from_json(text)
    if as_json is not None:
        return as_json
    clean = _ALL_THREE.sub(" <options> ", _MARKDOWN.sub("", text))
    segment, rest = _decisive_segment(clean)
    if segment is None:
        reason = "refusal" if _REFUSAL.search(clean) else "no_direction"
        return ParsedAnswer(None, reason)
    if _REFUSAL.search(segment) or _REFUSAL.search(rest):
        return ParsedAnswer(None, "refusal")
    return _judge(segment)


def _from_json(text: str) -> ParsedAnswer | None:
    stripped = text.strip()
    if not stripped.startswith("{"):
        return None
    try:
        data = json.loads(stripped)
    except ValueError:
        return None  # truncated JSON: read as free text
    if not isinstance(data, dict):
        return None
    direction = data.get("direction")
    command = Command.from_word(direction) if isinstance(direction, str) else None
    return ParsedAnswer(command, None if command else "bad_json")


def _decisive_segment(clean: str) -> tuple[str | None, str]:
    """The segment that decides and the text after it (checked for refusals)."""
    markers = list(_MARKER.finditer(clean))
    if markers:
        after = clean[markers[-1].end() :]
        pieces = [p for p in _SENTENCE_END.split(after) if p.strip()]
        if pieces and _DIRECTION.search(pieces[0]):
            rest_start = after.find(pieces[0]) + len(pieces[0])
            return pieces[0], after[rest_start:]
    sentences = _SENTENCE_END.split(clean)
    for index in range(len(sentences) - 1, -1, -1):
        if _DIRECTION.search(_NOT_A_DIRECTION.sub(" ", sentences[index])):
            return sentences[index], " ".join(sentences[index + 1 :])
    return None, ""


def _judge(segment: str) -> ParsedAnswer:
    segment = _NOT_A_DIRECTION.sub(" ", segment)
    affirmed: set[Command] = set()
    negated = False
    for match in _DIRECTION.finditer(segment):
        command = Command.from_word(match.group(1))
        if command is None:
            continue
        before = " ".join(segment[: match.start()].split()[-_NEGATION_WINDOW_WORDS:])
        if _NEGATION.search(before) or _NEGATED_AFTER.search(segment[match.end() :]):
            negated = True
        else:
            affirmed.add(command)
    if len(affirmed) == 1:
        return ParsedAnswer(affirmed.pop())
    if affirmed:
        return ParsedAnswer(None, "ambiguous")
    return ParsedAnswer(None, "negated" if negated else "no_direction")
