"""Generators of malformed and mutated messages, each with the reason a receiver must count it
under. Deterministic for a seed; no zenoh, no I/O (the tests and `bench/` publish them).

`frame_cases` targets the advisor (payloads for `codriver/<vehicle>/frame`), with the server's
drop reasons: the codec's (`ProtocolError.REASONS`) and the server's own (`vehicle_mismatch`,
`bad_jpeg`, `size_mismatch`, and `too_large` / `bad_key` at intake). `instruction_cases`
targets a car (payloads for `codriver/<vehicle>/instruction`), with the instruction cache's
reasons (`malformed`, `wrong_vehicle`, `unknown_frame`, `older_frame`). Expected reasons come
from how a case is built, not from the receiver's code; random bytes get theirs from msgpack
alone.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from shared import (
    MAX_IMAGE_BYTES,
    MAX_MESSAGE_BYTES,
    MAX_REASONING_CHARS,
    Command,
    Control,
    ControlAction,
    Frame,
    Instruction,
    Mode,
    Telemetry,
    encode,
    encode_jpeg,
)

ANY_DECODE_REASON = "any_decode_reason"  # random bytes: some codec reason, decided by msgpack


@dataclass(frozen=True, slots=True)
class Case:
    kind: str  # the input class, for the figures
    payload: bytes
    reason: str | tuple[str, ...]  # the counter it must land in (one of several for replays)
    key_vehicle: str = ""  # frames: the vehicle whose key it is published on


def _pack(value: Any) -> bytes:
    return msgpack.packb(value, use_bin_type=True)


def shape_reason(payload: bytes) -> str | None:
    """The codec reason of bytes that are no valid map, judged by msgpack alone; None for a map
    (whose reason this module cannot tell without the message rules)."""
    if len(payload) > MAX_MESSAGE_BYTES:
        return "too_large"
    try:
        value = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except ValueError:
        return "not_msgpack"
    return None if type(value) is dict else "not_a_map"


def _jpeg(width: int, height: int, seed: int) -> bytes:
    rng = np.random.default_rng(seed)
    return encode_jpeg(rng.integers(40, 200, (height, width, 3), dtype=np.uint8), 80)


JPEG_W, JPEG_H = 64, 32
JPEG = _jpeg(JPEG_W, JPEG_H, 0)
# Cut before the start-of-scan header: no decoder can make an image of that.
_JPEG_HEADER_END = JPEG.index(b"\xff\xda")
_TOO_LARGE = b"\x00" * (MAX_MESSAGE_BYTES + 1)
_HUGE_IMAGE = b"\xff\xd8" + b"\x00" * (MAX_IMAGE_BYTES - 1)  # one byte over the image limit


def valid_frame(vehicle: str, seq: int) -> Frame:
    return Frame(
        vehicle=vehicle,
        seq=seq,
        t_capture_ns=1_000_000 + seq,
        width=JPEG_W,
        height=JPEG_H,
        image=JPEG,
        meta={"scenario": "fuzz", "x_m": 0.5},
    )


def _bad_values(field: str) -> list[Any]:
    """Values that break a field's rule (type, range or size), all encodable by msgpack."""
    ints = [-1, 2**64 - 1, "1", 1.5, True, None, [1], b"\x01"]
    ids = [5, "", "x" * 65, "bad id!", "car/1", None, b"car-1", "é" * 3]
    names = [7, None, "x" * 257, ["a"]]
    table: dict[str, list[Any]] = {
        "vehicle": ids,
        "server": ids,
        "seq": ints,
        "frame_seq": ints,
        "t_capture_ns": ints,
        "t_server_recv_ns": ints,
        "t_server_done_ns": ints,
        "width": [0, 4097, -5, "64", 64.0, None],
        "height": [0, 4097, -5, "32", 32.0, None],
        "encoding": ["png", 1, None, "JPEG"],
        "image": ["text", b"", 5, None, [1, 2]],
        "meta": [
            [1, 2],
            "meta",
            5,
            {"x": float("nan")},
            {"x": float("inf")},
            {"k" * 65: 1},
            {f"k{i}": i for i in range(65)},
            {"a": {"b": {"c": {"d": {"e": {"f": 1}}}}}},
            {"list": list(range(65))},
            {"big": 2**64 - 1},
            {"ts": msgpack.Timestamp(1, 0)},
            {"ext": msgpack.ExtType(5, b"x")},
        ],
        "command": ["UP", "left", 1, True, ["LEFT"], "STRAIGHT!"],
        "confidence": [2.0, -0.1, float("nan"), float("inf"), "0.5", True],
        "backend": names,
        "model": names,
        "reasoning": ["x" * (MAX_REASONING_CHARS + 1), 5, b"text", ["a"]],
    }
    return table[field]


_FRAME_REQUIRED = ("vehicle", "seq", "t_capture_ns", "width", "height", "image")
_INSTRUCTION_REQUIRED = (
    "vehicle", "frame_seq", "t_capture_ns", "backend", "model", "server",
    "t_server_recv_ns", "t_server_done_ns",
)  # fmt: skip
_FRAME_FIELDS = (*_FRAME_REQUIRED, "encoding", "meta")
_INSTRUCTION_FIELDS = (*_INSTRUCTION_REQUIRED, "command", "confidence", "reasoning")


def _structural(rng: random.Random, wire: dict[str, Any], kind_other: bytes) -> Case:
    """The classes both receivers share; `wire` is a valid message map to mutate."""
    valid = _pack(wire)
    choice = rng.randrange(11)
    if choice == 0:
        payload = rng.randbytes(rng.randrange(0, 300))
        reason = shape_reason(payload)
        if reason is None:  # a random map: make it one that cannot be anything
            payload = b"\xc1" + payload
            reason = "not_msgpack"
        return Case("random_bytes", payload, reason)
    if choice == 1:
        return Case("truncated", valid[: rng.randrange(0, len(valid))], "not_msgpack")
    if choice == 2:
        return Case("trailing_bytes", valid + rng.randbytes(rng.randrange(1, 8)), "not_msgpack")
    if choice == 3:
        nasty = [
            b"\x91" * 5000 + b"\xc0",  # nested 5000 deep
            b"\xdd\xff\xff\xff\xff",  # an array of 4 billion entries, announced
            b"\xdf\xff\xff\xff\xff",
            b"\xc6\xff\xff\xff\xff",  # a 4 GiB bin, announced
            _pack({1: 2}),  # a non-string map key
            b"\xc1",  # the one byte msgpack never uses
        ]
        return Case("hostile_msgpack", rng.choice(nasty), "not_msgpack")
    if choice == 4:
        top = rng.choice([[1, 2], 5, "frame", b"bin", None, 1.5, msgpack.ExtType(1, b"x")])
        return Case("not_a_map", _pack(top), "not_a_map")
    if choice == 5:
        mutated = dict(wire)
        bad_v = rng.choice([2, 99, 0, -1, "1", 1.0, True, None, "missing"])
        if bad_v == "missing":
            del mutated["v"]
        else:
            mutated["v"] = bad_v
        return Case("wrong_version", _pack(mutated), "version")
    if choice == 6:
        mutated = dict(wire)
        bad_kind = rng.choice(["nope", 5, None, "missing", "FRAME", "other"])
        if bad_kind == "missing":
            del mutated["kind"]
        elif bad_kind == "other":
            return Case("wrong_kind", kind_other, "kind")
        else:
            mutated["kind"] = bad_kind
        return Case("wrong_kind", _pack(mutated), "kind")
    required = _FRAME_REQUIRED if wire["kind"] == "frame" else _INSTRUCTION_REQUIRED
    fields = _FRAME_FIELDS if wire["kind"] == "frame" else _INSTRUCTION_FIELDS
    if choice == 7:
        mutated = dict(wire)
        del mutated[rng.choice(required)]
        return Case("missing_field", _pack(mutated), "missing_field")
    if choice == 8:
        mutated = dict(wire)
        mutated["unknown_extra"] = rng.randbytes(4)  # ignored: the rest must still be judged
        field = rng.choice(fields)
        mutated[field] = rng.choice(_bad_values(field))
        return Case("wrong_type", _pack(mutated), "bad_field")
    if choice == 9:
        mutated = dict(wire)
        if wire["kind"] == "frame":
            mutated[rng.choice(["image", "vehicle"])] = (
                _HUGE_IMAGE if rng.random() < 0.5 else "v" * 100_000
            )
        else:
            mutated[rng.choice(["reasoning", "model", "vehicle"])] = "r" * 1_000_000
        return Case("huge_field", _pack(mutated), "bad_field")
    return Case("too_large", _TOO_LARGE, "too_large")


def _weighted(rng: random.Random, wire: dict[str, Any], kind_other: bytes) -> Case:
    """Structural cases, with the multi-megabyte ones kept rare (they cost time, not cover)."""
    while True:
        case = _structural(rng, wire, kind_other)
        if case.kind not in ("huge_field", "too_large") or rng.random() < 0.02:
            return case


def frame_cases(count: int, vehicles: Sequence[str], seed: int = 0) -> Iterator[Case]:
    """`count` bad frames, the i-th on `vehicles[i % len(vehicles)]`'s key (its own vehicle
    id inside, except for vehicle_mismatch; bad_key ones go to an invalid key instead)."""
    rng = random.Random(seed)
    for seq in range(1, count + 1):
        vehicle = vehicles[seq % len(vehicles)]
        other = encode(
            Telemetry(
                vehicle=vehicle, t_ns=1, mode=Mode.FALLBACK, steering=0.0, throttle=0.5,
                loop_hz=30.0,
            )
        )  # fmt: skip
        frame = valid_frame(vehicle, seq)
        wire = frame.to_map()
        pick = rng.random()
        if pick < 0.70:
            case = _weighted(rng, wire, other)
            yield Case(case.kind, case.payload, case.reason, vehicle)
        elif pick < 0.78:
            mismatch = encode(valid_frame("other", seq))
            yield Case("vehicle_mismatch", mismatch, "vehicle_mismatch", vehicle)
        elif pick < 0.88:
            wire["image"] = rng.choice(
                [
                    rng.randbytes(rng.randrange(1, 400)).lstrip(b"\xff") or b"x",
                    JPEG[: rng.randrange(2, _JPEG_HEADER_END)],
                    b"\xff\xd8" + rng.randbytes(rng.randrange(1, 400)).replace(b"\xff", b"\x00"),
                ]
            )
            yield Case("bad_jpeg", _pack(wire), "bad_jpeg", vehicle)
        elif pick < 0.95:
            wire["width"], wire["height"] = rng.choice([(JPEG_W + 1, JPEG_H), (32, 64), (1, 1)])
            yield Case("size_mismatch", _pack(wire), "size_mismatch", vehicle)
        else:
            bad_key = rng.choice(["x" * 65, "a.b", "car\u00e9", "a b"])
            yield Case("bad_key", encode(frame), "bad_key", bad_key)


def _instruction(vehicle: str, seq: int, t_capture_ns: int, command: Command) -> Instruction:
    return Instruction(
        vehicle=vehicle,
        frame_seq=seq,
        t_capture_ns=t_capture_ns,
        command=command,
        confidence=0.9,
        backend="fuzz",
        model="fuzz",
        server="forger",
        t_server_recv_ns=1,
        t_server_done_ns=2,
        reasoning="forged",
    )


def instruction_cases(
    count: int, vehicle: str, real: Callable[[], Sequence[bytes]], seed: int = 0
) -> Iterator[Case]:
    """`count` bad instructions for `vehicle`'s car. Every valid-looking one says LEFT (so a
    test can tell if one was ever used). `real()` gives genuine instructions seen so far, for
    replays; replays are rejected as older_frame or, once their frame left the car's window,
    late."""
    rng = random.Random(seed)
    other = encode(Control(vehicle=vehicle, action=ControlAction.STOP, reason="fuzz"))
    for index in range(count):
        forged = _instruction(vehicle, 10**12 + index, rng.randrange(0, 2**62), Command.LEFT)
        pick = rng.random()
        seen = real()
        if pick < 0.70:
            yield _weighted(rng, forged.to_map(), other)
        elif pick < 0.80:
            wrong = _instruction("car-9", 1, 1, Command.LEFT)
            yield Case("wrong_vehicle", encode(wrong), "wrong_vehicle")
        elif pick < 0.90 or not seen:
            yield Case("unknown_frame", encode(forged), "unknown_frame")
        else:
            yield Case("replay", rng.choice(list(seen)), ("older_frame", "late"))


def car_reason(case: Case) -> str | tuple[str, ...]:
    """The instruction cache's reason for a case: every codec reason is `malformed` there."""
    if case.kind in ("wrong_vehicle", "unknown_frame", "replay"):
        return case.reason
    return "malformed"
