"""The instruction vocabulary, defined once: what the advisor may tell the car."""

from __future__ import annotations

import enum


class Command(enum.StrEnum):
    """A high-level instruction: which side of the obstacles has the larger free space.

    The order is the row order of the policy's action-value matrix V (LEFT, MIDDLE, RIGHT).
    """

    LEFT = "LEFT"
    MIDDLE = "MIDDLE"
    RIGHT = "RIGHT"

    @property
    def row(self) -> int:
        """Row of this command in the policy's V matrix and class vector p."""
        return _ORDER.index(self)

    @classmethod
    def from_row(cls, row: int) -> Command:
        return _ORDER[row]

    @classmethod
    def from_word(cls, word: str) -> Command | None:
        """Read one word of an answer ('left', 'Straight', 'MIDDLE'); None if it names no command.

        The paper reads STRAIGHT (and CENTER) as MIDDLE.
        """
        return _WORDS.get(word.strip().upper())

    def mirrored(self) -> Command:
        """The command for the horizontally flipped scene (LEFT <-> RIGHT)."""
        return _MIRROR[self]


_ORDER = (Command.LEFT, Command.MIDDLE, Command.RIGHT)
_WORDS = {
    "LEFT": Command.LEFT,
    "MIDDLE": Command.MIDDLE,
    "STRAIGHT": Command.MIDDLE,
    "CENTER": Command.MIDDLE,
    "CENTRE": Command.MIDDLE,
    "RIGHT": Command.RIGHT,
}
_MIRROR = {Command.LEFT: Command.RIGHT, Command.MIDDLE: Command.MIDDLE, Command.RIGHT: Command.LEFT}
