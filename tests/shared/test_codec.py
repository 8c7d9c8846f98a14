"""The codec: round trips, determinism, clear errors, and no exception but ProtocolError ever."""

from __future__ import annotations

import math
from typing import Any

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shared import (
    MAX_IMAGE_BYTES,
    MAX_MESSAGE_BYTES,
    Command,
    Control,
    ControlAction,
    Frame,
    Instruction,
    Message,
    Mode,
    ProtocolError,
    Telemetry,
    decode,
    decode_as,
    encode,
)

FUZZ = settings(max_examples=10_000, deadline=None, suppress_health_check=list(HealthCheck))

ids = st.from_regex(r"[A-Za-z0-9_-]{1,64}", fullmatch=True)
u64 = st.integers(0, 2**63 - 1)
unit = st.floats(0.0, 1.0)
commands = st.none() | st.sampled_from(list(Command))
scalars = (
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**63 - 1)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=20)
    | st.binary(max_size=20)
)
nested = st.lists(scalars, max_size=4) | st.dictionaries(st.text(max_size=8), scalars, max_size=4)
meta_values = scalars | nested | st.lists(nested, max_size=3)  # depth <= 3, within the limit

frames = st.builds(
    Frame,
    vehicle=ids,
    seq=u64,
    t_capture_ns=u64,
    width=st.integers(1, 4096),
    height=st.integers(1, 4096),
    image=st.binary(min_size=1, max_size=64),
    meta=st.none() | st.dictionaries(st.text(max_size=10), meta_values, max_size=5),
    camera=st.none()
    | st.fixed_dictionaries(
        {
            "hfov_deg": st.floats(20, 170),
            "height_m": st.floats(0.02, 3.0),
            "pitch_deg": st.floats(-60, 30),
        }
    ),
)
instructions = st.builds(
    Instruction,
    vehicle=ids,
    frame_seq=u64,
    t_capture_ns=u64,
    command=commands,
    confidence=st.none() | unit,
    backend=st.text(max_size=20),
    model=st.text(max_size=20),
    server=ids,
    t_server_recv_ns=u64,
    t_server_done_ns=u64,
    reasoning=st.none() | st.text(max_size=100),
)
telemetries = st.builds(
    Telemetry,
    vehicle=ids,
    t_ns=u64,
    mode=st.sampled_from(list(Mode)),
    steering=st.floats(-1.0, 1.0),
    throttle=unit,
    command=commands,
    instruction_age_s=st.none() | st.floats(0, 1e6),
    loop_hz=st.floats(0, 1e4),
)
controls = st.builds(
    Control, vehicle=ids, action=st.sampled_from(list(ControlAction)), reason=st.text(max_size=50)
)
messages = frames | instructions | telemetries | controls


def _frame(**changes: Any) -> dict[str, Any]:
    wire = Frame(vehicle="car-1", seq=3, t_capture_ns=99, width=320, height=160, image=b"jpg")
    return {**wire.to_map(), **changes}


def _reject(wire: Any) -> ProtocolError:
    with pytest.raises(ProtocolError) as caught:
        decode(msgpack.packb(wire, use_bin_type=True))
    return caught.value


@given(messages)
@settings(max_examples=500, deadline=None)
def test_round_trip_and_determinism(message: Message) -> None:
    data = encode(message)
    again = decode(data)
    assert again == message
    assert encode(again) == data


def test_meta_key_order_does_not_change_bytes() -> None:
    def frame(meta: dict[str, Any]) -> Frame:
        return Frame(vehicle="v", seq=0, t_capture_ns=0, width=1, height=1, image=b"x", meta=meta)

    assert encode(frame({"a": 1, "b": {"d": 2, "c": 3}})) == encode(
        frame({"b": {"c": 3, "d": 2}, "a": 1})
    )


def test_unknown_fields_are_ignored() -> None:
    frame = decode(msgpack.packb(_frame(extra="from the future", more=[1, 2])))
    assert isinstance(frame, Frame) and frame.seq == 3


def test_newer_version_is_rejected_clearly() -> None:
    err = _reject(_frame(v=2))
    assert err.reason == "version"
    assert "newer" in str(err) and "\n" not in str(err)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"vehicle": "car/1"}, "vehicle"),
        ({"vehicle": "x" * 65}, "vehicle"),
        ({"vehicle": ""}, "vehicle"),
        ({"seq": -1}, "seq"),
        ({"seq": True}, "seq"),
        ({"seq": 1.0}, "seq"),
        ({"t_capture_ns": "5"}, "t_capture_ns"),
        ({"encoding": "png"}, "encoding"),
        ({"width": 0}, "width"),
        ({"height": 4097}, "height"),
        ({"image": "text"}, "image"),
        ({"image": b""}, "image"),
        ({"meta": [1, 2]}, "meta"),
        ({"meta": {"k": float("nan")}}, "meta"),
        ({"camera": {"hfov_deg": 90.0}}, "camera"),
        ({"camera": {"hfov_deg": 200.0, "height_m": 0.2, "pitch_deg": 0.0}}, "camera.hfov_deg"),
        ({"camera": {"hfov_deg": 90.0, "height_m": "high", "pitch_deg": 0.0}}, "camera.height_m"),
    ],
)
def test_bad_frame_fields_name_the_field(changes: dict[str, Any], field: str) -> None:
    err = _reject(_frame(**changes))
    assert err.reason == "bad_field"
    assert str(err).startswith(f"bad_field: {field}")


def test_image_size_limit() -> None:
    assert _reject(_frame(image=b"x" * (MAX_IMAGE_BYTES + 1))).reason == "bad_field"
    assert decode(msgpack.packb(_frame(image=b"x" * MAX_IMAGE_BYTES))).KIND == "frame"
    with pytest.raises(ProtocolError) as caught:
        decode(b"\x00" * (MAX_MESSAGE_BYTES + 1))
    assert caught.value.reason == "too_large"


def test_instruction_rules() -> None:
    good = Instruction(
        vehicle="car-1", frame_seq=1, t_capture_ns=2, command=Command.RIGHT, confidence=0.5,
        backend="vision", model="m", server="s", t_server_recv_ns=3, t_server_done_ns=4,
    ).to_map()  # fmt: skip
    assert _reject({**good, "command": "STRAIGHT"}).reason == "bad_field"
    assert _reject({**good, "confidence": 1.5}).reason == "bad_field"
    assert _reject({**good, "reasoning": "x" * 4097}).reason == "bad_field"
    nil = decode(msgpack.packb({**good, "command": None, "confidence": None}))
    assert isinstance(nil, Instruction) and nil.command is None
    absent = {k: v for k, v in good.items() if k not in ("command", "confidence", "reasoning")}
    assert decode(msgpack.packb(absent)) == nil
    missing = {k: v for k, v in good.items() if k != "server"}
    assert _reject(missing).reason == "missing_field"


def test_the_next_decision_follows_a_command_that_says_where_it_ends() -> None:
    good = Instruction(
        vehicle="car-1", frame_seq=1, t_capture_ns=2, command=Command.RIGHT, backend="oracle",
        model="m", server="s", t_server_recv_ns=3, t_server_done_ns=4, valid_for_m=2.0,
        then_command=Command.LEFT, then_valid_for_m=5.5,
    )  # fmt: skip
    assert decode(encode(good)) == good
    wire = good.to_map()
    assert decode(msgpack.packb({**wire, "then_valid_for_m": None})) is not None  # car's reach
    for broken, field in (
        ({"valid_for_m": None}, "then_command"),  # from where would it hold?
        ({"command": None}, "then_command"),
        ({"then_valid_for_m": 1.5}, "then_valid_for_m"),  # it ends before the first one does
        ({"then_command": None}, "then_valid_for_m"),
    ):
        error = _reject({**wire, **broken})
        assert error.reason == "bad_field" and field in str(error), (broken, error)


def test_telemetry_and_control_ranges() -> None:
    telemetry = Telemetry(
        vehicle="c", t_ns=1, mode=Mode.FALLBACK, steering=-1, throttle=0, loop_hz=30
    ).to_map()
    assert telemetry["steering"] == -1.0 and isinstance(telemetry["steering"], float)
    assert _reject({**telemetry, "steering": 1.01}).reason == "bad_field"
    assert _reject({**telemetry, "throttle": math.inf}).reason == "bad_field"
    assert _reject({**telemetry, "mode": "driving"}).reason == "bad_field"
    control = Control(vehicle="c", action=ControlAction.STOP, reason="operator").to_map()
    assert _reject({**control, "action": "explode"}).reason == "bad_field"


def test_shape_errors() -> None:
    assert _reject([1, 2, 3]).reason == "not_a_map"
    assert _reject({"kind": "frame"}).reason == "version"
    assert _reject({"v": 1, "kind": "telegram"}).reason == "kind"
    with pytest.raises(ProtocolError) as caught:
        decode(b"\xc1")
    assert caught.value.reason == "not_msgpack"


def test_decode_as_checks_the_kind() -> None:
    data = encode(Control(vehicle="c", action=ControlAction.RESUME))
    with pytest.raises(ProtocolError) as caught:
        decode_as(data, Frame)
    assert caught.value.reason == "kind"
    assert decode_as(data, Control).action is ControlAction.RESUME


def test_constructing_an_invalid_message_fails_the_same_way() -> None:
    with pytest.raises(ProtocolError):
        Telemetry(vehicle="c", t_ns=1, mode=Mode.ADVISED, steering=2.0, throttle=0, loop_hz=1)


def _only_protocol_errors(data: bytes) -> None:
    try:
        decode(data)
    except ProtocolError as err:
        assert err.reason in ProtocolError.REASONS
        assert "\n" not in str(err)


@FUZZ
@given(st.binary(max_size=256))
def test_random_bytes_raise_only_protocol_errors(data: bytes) -> None:
    _only_protocol_errors(data)


@FUZZ
@given(messages, st.data())
def test_mutated_messages_raise_only_protocol_errors(message: Message, data: st.DataObject) -> None:
    raw = bytearray(encode(message))
    for _ in range(data.draw(st.integers(1, 4))):
        action = data.draw(st.sampled_from(["flip", "cut", "insert"]))
        at = data.draw(st.integers(0, max(len(raw) - 1, 0)))
        if action == "flip" and raw:
            raw[at] ^= data.draw(st.integers(1, 255))
        elif action == "cut":
            del raw[at:]
        else:
            raw[at:at] = data.draw(st.binary(min_size=1, max_size=8))
    _only_protocol_errors(bytes(raw))


@settings(max_examples=2_000, deadline=None)
@given(messages, st.data())
def test_fields_replaced_with_any_value_raise_only_protocol_errors(
    message: Message, data: st.DataObject
) -> None:
    wire = message.to_map()
    key = data.draw(st.sampled_from(sorted(wire)))
    wire[key] = data.draw(meta_values)
    _only_protocol_errors(msgpack.packb(wire, use_bin_type=True))
