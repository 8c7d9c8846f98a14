"""The four messages of protocol version 1, as validated immutable dataclasses.

Every field is checked (type, range, size) when a message is built, so an invalid message can be
neither received nor sent. The field order here is the order on the wire; never reuse or
reorder a field: add new optional ones at the end and bump nothing (readers ignore unknowns).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Callable, Mapping
from typing import Any, ClassVar

from shared.commands import Command
from shared.errors import ProtocolError
from shared.keys import is_valid_id

SCHEMA_VERSION = 1
MAX_IMAGE_BYTES = 4 * 1024 * 1024
MAX_DIMENSION_PX = 4096
MAX_REASONING_CHARS = 4096
MAX_NAME_CHARS = 256  # backend, model and control reason strings
MAX_META_ENTRIES = 64
MAX_META_DEPTH = 4
_MAX_INT = 2**63 - 1


class Mode(enum.StrEnum):
    """How the car is driving: with a fresh instruction, on its own class head, or not at all."""

    ADVISED = "advised"
    FALLBACK = "fallback"
    STOPPED = "stopped"


class ControlAction(enum.StrEnum):
    STOP = "stop"
    RESUME = "resume"


Check = Callable[[str, Any], Any]


def _bad(name: str, detail: str) -> ProtocolError:
    return ProtocolError("bad_field", f"{name}: {detail}")


def _int_in(low: int, high: int) -> Check:
    def check(name: str, value: Any) -> int:
        if type(value) is not int or not low <= value <= high:
            raise _bad(name, f"expected an integer in {low}..{high}, got {_show(value)}")
        return value

    return check


def _float_in(low: float, high: float) -> Check:
    def check(name: str, value: Any) -> float:
        if type(value) not in (int, float) or not low <= value <= high:
            raise _bad(name, f"expected a number in {low}..{high}, got {_show(value)}")
        return float(value)

    return check


def _non_negative_float(name: str, value: Any) -> float:
    if type(value) not in (int, float) or not (value >= 0 and math.isfinite(value)):
        raise _bad(name, f"expected a finite number >= 0, got {_show(value)}")
    return float(value)


CAMERA_GEOMETRY = {  # the frame camera's geometry: key -> (low, high)
    "hfov_deg": (20.0, 170.0),  # horizontal field of view of the whole frame
    "height_m": (0.02, 3.0),  # above the floor
    "pitch_deg": (-60.0, 30.0),  # negative looks down
}


def _camera_geometry(name: str, value: Any) -> dict[str, float]:
    if type(value) is not dict or set(value) != set(CAMERA_GEOMETRY):
        raise _bad(name, f"expected a map of {', '.join(CAMERA_GEOMETRY)}, got {_show(value)}")
    return {
        key: _float_in(low, high)(f"{name}.{key}", value[key])
        for key, (low, high) in CAMERA_GEOMETRY.items()
    }


def _text(max_chars: int) -> Check:
    def check(name: str, value: Any) -> str:
        if type(value) is not str or len(value) > max_chars:
            raise _bad(name, f"expected a string of at most {max_chars} characters")
        return value

    return check


def _identifier(name: str, value: Any) -> str:
    if type(value) is not str or not is_valid_id(value):
        raise _bad(name, "expected 1-64 characters of [A-Za-z0-9_-]")
    return value


def _one_of(enum_type: type[enum.StrEnum]) -> Check:
    allowed = ", ".join(member.value for member in enum_type)

    def check(name: str, value: Any) -> enum.StrEnum:
        if type(value) is not str and not isinstance(value, enum_type):
            raise _bad(name, f"expected one of {allowed}, got {_show(value)}")
        try:
            return enum_type(value)
        except ValueError:
            raise _bad(name, f"expected one of {allowed}, got {_show(value)}") from None

    return check


def _exactly(expected: str) -> Check:
    def check(name: str, value: Any) -> str:
        if type(value) is not str or value != expected:
            raise _bad(name, f"expected {expected!r}, got {_show(value)}")
        return value

    return check


def _image_bytes(name: str, value: Any) -> bytes:
    if type(value) is not bytes or not 0 < len(value) <= MAX_IMAGE_BYTES:
        raise _bad(name, f"expected 1..{MAX_IMAGE_BYTES} bytes")
    return value


def _meta(name: str, value: Any) -> dict[str, Any]:
    _check_meta_value(name, value, depth=0)
    if type(value) is not dict:
        raise _bad(name, "expected a map")
    canonical: dict[str, Any] = _canonical(value)
    return canonical


def _check_meta_value(name: str, value: Any, depth: int) -> None:
    if depth > MAX_META_DEPTH:
        raise _bad(name, f"nested deeper than {MAX_META_DEPTH}")
    if type(value) is dict:
        if len(value) > MAX_META_ENTRIES:
            raise _bad(name, f"more than {MAX_META_ENTRIES} entries")
        for key, item in value.items():
            if type(key) is not str or len(key) > 64:
                raise _bad(name, "map keys must be strings of at most 64 characters")
            _check_meta_value(f"{name}.{key}", item, depth + 1)
    elif type(value) is list:
        if len(value) > MAX_META_ENTRIES:
            raise _bad(name, f"more than {MAX_META_ENTRIES} entries")
        for item in value:
            _check_meta_value(name, item, depth + 1)
    elif type(value) is float:
        if not math.isfinite(value):
            raise _bad(name, "numbers must be finite")
    elif type(value) is int:
        if not -_MAX_INT - 1 <= value <= _MAX_INT:
            raise _bad(name, "integers must fit in 64 bits")
    elif value is not None and type(value) not in (bool, str, bytes):
        raise _bad(name, f"unsupported value {_show(value)}")


def _canonical(value: Any) -> Any:
    """Sorted map keys all the way down, so equal metadata encodes to equal bytes."""
    if type(value) is dict:
        return {key: _canonical(value[key]) for key in sorted(value)}
    if type(value) is list:
        return [_canonical(item) for item in value]
    return value


def _optional(check: Check) -> Check:
    def optional(name: str, value: Any) -> Any:
        return None if value is None else check(name, value)

    return optional


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _field(check: Check, **kwargs: Any) -> Any:
    return dataclasses.field(metadata={"check": check}, **kwargs)


_u64 = _int_in(0, _MAX_INT)
_steering = _float_in(-1.0, 1.0)
_unit = _float_in(0.0, 1.0)


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Message:
    """Base of the protocol's messages; subclasses set KIND and declare checked fields."""

    KIND: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for name, check, _ in _specs(type(self)):
            object.__setattr__(self, name, check(name, getattr(self, name)))

    def to_map(self) -> dict[str, Any]:
        """The msgpack map of this message, keys in wire order."""
        wire: dict[str, Any] = {"v": SCHEMA_VERSION, "kind": self.KIND}
        for name, _, _ in _specs(type(self)):
            value = getattr(self, name)
            wire[name] = value.value if isinstance(value, enum.Enum) else value
        return wire

    @classmethod
    def from_map(cls, wire: Mapping[str, Any]) -> Message:
        """Build from a decoded map (version and kind already checked); unknown keys ignored."""
        values: dict[str, Any] = {}
        for name, _, required in _specs(cls):
            if name in wire:
                values[name] = wire[name]
            elif required:
                raise ProtocolError("missing_field", f"{cls.KIND} has no {name!r}")
        return cls(**values)


_SPECS: dict[type[Message], tuple[tuple[str, Check, bool], ...]] = {}


def _specs(cls: type[Message]) -> tuple[tuple[str, Check, bool], ...]:
    """(name, check, required) of each field in wire order, computed once per class."""
    specs = _SPECS.get(cls)
    if specs is None:
        specs = tuple(
            (spec.name, spec.metadata["check"], spec.default is dataclasses.MISSING)
            for spec in dataclasses.fields(cls)
        )
        _SPECS[cls] = specs
    return specs


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Frame(Message):
    """A camera frame the car sends to the advisor. `seq` and `t_capture_ns` identify it."""

    KIND: ClassVar[str] = "frame"
    vehicle: str = _field(_identifier)
    seq: int = _field(_u64)
    t_capture_ns: int = _field(_u64)  # the car's monotonic clock at capture
    encoding: str = _field(_exactly("jpeg"), default="jpeg")
    width: int = _field(_int_in(1, MAX_DIMENSION_PX))
    height: int = _field(_int_in(1, MAX_DIMENSION_PX))
    image: bytes = _field(_image_bytes)
    meta: dict[str, Any] | None = _field(_optional(_meta), default=None)
    # where the camera sits and how wide it sees, so an advisor can measure the floor
    camera: dict[str, float] | None = _field(_optional(_camera_geometry), default=None)


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Instruction(Message):
    """The advisor's answer to one frame; `command` None means "alive, but no usable answer"."""

    KIND: ClassVar[str] = "instruction"
    vehicle: str = _field(_identifier)
    frame_seq: int = _field(_u64)  # echoed from the frame
    t_capture_ns: int = _field(_u64)  # echoed from the frame: the car's clock, not the server's
    command: Command | None = _field(_optional(_one_of(Command)), default=None)
    confidence: float | None = _field(_optional(_unit), default=None)
    backend: str = _field(_text(MAX_NAME_CHARS))
    model: str = _field(_text(MAX_NAME_CHARS))
    server: str = _field(_identifier)
    t_server_recv_ns: int = _field(_u64)  # server clock; only the difference is meaningful
    t_server_done_ns: int = _field(_u64)
    reasoning: str | None = _field(_optional(_text(MAX_REASONING_CHARS)), default=None)
    # how far past the frame's capture point the command holds (the decision it is about is
    # then passed), so a car can age advice by the distance it drove; None: not known
    valid_for_m: float | None = _field(_optional(_non_negative_float), default=None)
    # the next decision, when the advisor sees it: the command from valid_for_m on, up to
    # then_valid_for_m past the capture point (None: the car's own reach past valid_for_m),
    # so a car need not wait for a fresh answer at every decision
    then_command: Command | None = _field(_optional(_one_of(Command)), default=None)
    then_valid_for_m: float | None = _field(_optional(_non_negative_float), default=None)

    def __post_init__(self) -> None:
        Message.__post_init__(self)  # not super(): slots dataclasses lose its cell
        problem = next_decision_problem(
            self.command, self.valid_for_m, self.then_command, self.then_valid_for_m
        )
        if problem is not None:
            raise _bad(*problem)


def next_decision_problem(
    command: object, valid_for_m: float | None, then_command: object, then_valid_for_m: float | None
) -> tuple[str, str] | None:
    """(field, why) when an answer's next decision cannot follow its command, else None: a
    then_command needs a command and its valid_for_m, a then_valid_for_m needs a then_command
    and ends no sooner than valid_for_m. Shared by the decoder and a server checking its
    backends' answers."""
    if then_command is not None and (command is None or valid_for_m is None):
        return "then_command", "needs a command and its valid_for_m to follow"
    if then_valid_for_m is not None and (
        then_command is None or then_valid_for_m < (valid_for_m or 0.0)
    ):
        return "then_valid_for_m", "needs then_command and must be >= valid_for_m"
    return None


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Telemetry(Message):
    """The car's low-rate report of what it is doing and how fresh its advice is."""

    KIND: ClassVar[str] = "telemetry"
    vehicle: str = _field(_identifier)
    t_ns: int = _field(_u64)
    mode: Mode = _field(_one_of(Mode))
    steering: float = _field(_steering)
    throttle: float = _field(_unit)
    command: Command | None = _field(_optional(_one_of(Command)), default=None)
    instruction_age_s: float | None = _field(_optional(_non_negative_float), default=None)
    loop_hz: float = _field(_non_negative_float)


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Control(Message):
    """An operator's stop or resume for one car."""

    KIND: ClassVar[str] = "control"
    vehicle: str = _field(_identifier)
    action: ControlAction = _field(_one_of(ControlAction))
    reason: str = _field(_text(MAX_NAME_CHARS), default="")


MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.KIND: cls for cls in (Frame, Instruction, Telemetry, Control)
}
