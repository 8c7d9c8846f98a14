"""Zenoh key expressions of the protocol, under a configurable prefix (default `codriver`)."""

from __future__ import annotations

import re
from dataclasses import dataclass

DEFAULT_PREFIX = "codriver"

# Vehicle and server ids become one key chunk, so they may not hold '/', '*', '$', '#', '?' ...
ID_PATTERN = re.compile(r"[A-Za-z0-9_-]{1,64}")
_PREFIX_PATTERN = re.compile(r"[A-Za-z0-9_-]+(/[A-Za-z0-9_-]+)*")

TOPICS = ("frame", "instruction", "telemetry", "control")


def is_valid_id(value: str) -> bool:
    """True for 1-64 characters of [A-Za-z0-9_-]: a vehicle or server id."""
    return ID_PATTERN.fullmatch(value) is not None


def _require_id(value: str, what: str) -> str:
    if not is_valid_id(value):
        raise ValueError(f"{what} {value!r} must be 1-64 characters of [A-Za-z0-9_-]")
    return value


@dataclass(frozen=True, slots=True)
class Keys:
    """Builds and reads the protocol's key expressions.

    `codriver/<vehicle>/frame|instruction|telemetry|control`, liveliness tokens
    `codriver/@advisor/<server-id>` and `codriver/@vehicle/<vehicle>`.
    """

    prefix: str = DEFAULT_PREFIX

    def __post_init__(self) -> None:
        if _PREFIX_PATTERN.fullmatch(self.prefix) is None:
            raise ValueError(
                f"key prefix {self.prefix!r} must be '/'-separated chunks of [A-Za-z0-9_-]"
            )

    def topic(self, vehicle: str, topic: str) -> str:
        if topic not in TOPICS:
            raise ValueError(f"unknown topic {topic!r}; expected one of {', '.join(TOPICS)}")
        return f"{self.prefix}/{_require_id(vehicle, 'vehicle id')}/{topic}"

    def frame(self, vehicle: str) -> str:
        return self.topic(vehicle, "frame")

    def instruction(self, vehicle: str) -> str:
        return self.topic(vehicle, "instruction")

    def telemetry(self, vehicle: str) -> str:
        return self.topic(vehicle, "telemetry")

    def control(self, vehicle: str) -> str:
        return self.topic(vehicle, "control")

    def all_of(self, topic: str) -> str:
        """Every vehicle's `topic`, e.g. `codriver/*/frame` for the advisor's subscriber."""
        if topic not in TOPICS:
            raise ValueError(f"unknown topic {topic!r}; expected one of {', '.join(TOPICS)}")
        return f"{self.prefix}/*/{topic}"

    def advisor_token(self, server_id: str) -> str:
        return f"{self.prefix}/@advisor/{_require_id(server_id, 'server id')}"

    def vehicle_token(self, vehicle: str) -> str:
        return f"{self.prefix}/@vehicle/{_require_id(vehicle, 'vehicle id')}"

    def all_advisors(self) -> str:
        return f"{self.prefix}/@advisor/*"

    def all_vehicles(self) -> str:
        return f"{self.prefix}/@vehicle/*"

    def vehicle_of(self, key: str, topic: str) -> str | None:
        """The vehicle id in `<prefix>/<vehicle>/<topic>`, or None if `key` is not of that form."""
        head = self.prefix + "/"
        tail = "/" + topic
        if not (key.startswith(head) and key.endswith(tail)):
            return None
        vehicle = key[len(head) : len(key) - len(tail)]
        return vehicle if is_valid_id(vehicle) else None
