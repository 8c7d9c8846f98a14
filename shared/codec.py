"""msgpack encoding and decoding of the protocol's messages.

Decoding never raises anything but ProtocolError, whatever the bytes: receivers catch that one
type, count `err.reason`, and go on.
"""

from __future__ import annotations

from typing import TypeVar

import msgpack

from shared.errors import ProtocolError
from shared.messages import MAX_IMAGE_BYTES, MESSAGE_TYPES, SCHEMA_VERSION, Message

# The image plus generous room for the other fields and metadata.
MAX_MESSAGE_BYTES = MAX_IMAGE_BYTES + 64 * 1024

M = TypeVar("M", bound=Message)


def encode(message: Message) -> bytes:
    """Deterministic: equal messages give equal bytes (fields in wire order, float64, bin type)."""
    return msgpack.packb(message.to_map(), use_bin_type=True)


def decode(data: bytes) -> Message:
    """Decode and validate any protocol message."""
    if len(data) > MAX_MESSAGE_BYTES:
        raise ProtocolError("too_large", f"{len(data)} bytes > {MAX_MESSAGE_BYTES}")
    try:
        wire = msgpack.unpackb(data, raw=False, strict_map_key=True, use_list=True)
    except (ValueError, TypeError, msgpack.UnpackException) as err:
        raise ProtocolError("not_msgpack", type(err).__name__) from None
    if type(wire) is not dict:
        raise ProtocolError("not_a_map", f"top level is {type(wire).__name__}")
    version = wire.get("v")
    if type(version) is not int:
        raise ProtocolError("version", "missing or non-integer 'v'")
    if version > SCHEMA_VERSION:
        raise ProtocolError(
            "version", f"schema version {version} is newer than this build's {SCHEMA_VERSION}"
        )
    if version < 1:
        raise ProtocolError("version", f"invalid schema version {version}")
    kind = wire.get("kind")
    cls = MESSAGE_TYPES.get(kind) if type(kind) is str else None
    if cls is None:
        raise ProtocolError("kind", f"unknown kind {kind!r}"[:80])
    return cls.from_map(wire)


def decode_as(data: bytes, cls: type[M]) -> M:
    """Decode a message that must be of type `cls` (a Frame on a frame key, and so on)."""
    message = decode(data)
    if not isinstance(message, cls):
        raise ProtocolError("kind", f"expected {cls.KIND}, got {message.KIND}")
    return message
