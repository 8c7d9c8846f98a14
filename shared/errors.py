"""The project's error types.

CodriverError
├── ProtocolError   a message on the wire is invalid (decode or construction); `.reason` is a
│                   short stable code for counters, `str(err)` a one-line explanation
└── ConfigError     a configuration (flags, json5 file, TLS files) is unusable
"""

from __future__ import annotations


class CodriverError(Exception):
    """Base of every error codriver raises on purpose."""


class ProtocolError(CodriverError):
    """An invalid message. `reason` is one of REASONS, so receivers can count drops by cause."""

    REASONS = (
        "not_msgpack",  # bytes that do not unpack
        "too_large",  # payload over the size limit, before unpacking
        "not_a_map",  # top level is not a msgpack map
        "version",  # missing, malformed or newer schema version
        "kind",  # missing or unexpected `kind`
        "missing_field",
        "bad_field",  # wrong type, range or size
    )

    def __init__(self, reason: str, detail: str) -> None:
        if reason not in self.REASONS:
            raise ValueError(f"unknown protocol error reason {reason!r}")
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


class ConfigError(CodriverError):
    """A configuration that cannot be used; the message names the setting or file."""
