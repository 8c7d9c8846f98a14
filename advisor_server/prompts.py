"""The paper's prompts (appendix "Prompt engineering and results"), and user prompt files.

A prompt file is a `string.Template`: `$context` is the hallway sentence, `$options` the answer
words ("LEFT, MIDDLE, or RIGHT"). Unknown placeholders are a start-up error, not a silent hole.
"""

from __future__ import annotations

import string
from pathlib import Path

from shared import ConfigError

OPTIONS = "LEFT, MIDDLE, or RIGHT"

NAIVE = (
    "The image shows a toy car drives through a hallway that might have obstacles. "
    "Please output the future direction of the car as $options."
)

COT = (
    "$context\n"
    "Please answer the following 5 questions step by step:\n"
    "1. Identify any obstacle in the image.\n"
    "2. Describe the position of the obstacles in the hallway.\n"
    "3. Describe the position of empty space between the obstacles and the hallway wall.\n"
    "4. Describe which empty space is larger.\n"
    "5. Output the direction of larger empty space as $options."
)

BUILT_IN = {"naive": NAIVE, "cot": COT}


def load_prompt(spec: str, context: str) -> str:
    """`naive`, `cot`, or the path of a template file; returns the finished prompt text."""
    if spec in BUILT_IN:
        template = BUILT_IN[spec]
    else:
        path = Path(spec)
        try:
            template = path.read_text(encoding="utf-8")
        except OSError as err:
            raise ConfigError(
                f"--prompt {spec!r} is neither naive, cot nor a readable file: {err.strerror}"
            ) from None
    try:
        text = string.Template(template).substitute(context=context, options=OPTIONS)
    except (KeyError, ValueError) as err:
        raise ConfigError(
            f"prompt {spec!r}: bad placeholder {err} (use $context and $options, $$ for $)"
        ) from None
    if not text.strip():
        raise ConfigError(f"prompt {spec!r} is empty")
    return text
