"""A Frame goes out over zenoh and an Instruction comes back through a minimal responder."""

from __future__ import annotations

import queue

import zenoh

from shared import Command, Frame, Instruction, Keys, decode_as, encode, has_subscribers, undeclare
from tests.conftest import Loopback, wait_until


def test_frame_out_instruction_back(loopback: Loopback) -> None:
    keys = Keys()
    answers: queue.Queue[Instruction] = queue.Queue()
    frames_seen: list[Frame] = []

    def respond(sample: zenoh.Sample) -> None:
        frame = decode_as(sample.payload.to_bytes(), Frame)
        frames_seen.append(frame)
        reply = Instruction(
            vehicle=frame.vehicle,
            frame_seq=frame.seq,
            t_capture_ns=frame.t_capture_ns,
            command=Command.LEFT,
            backend="test",
            model="responder",
            server="srv-1",
            t_server_recv_ns=1,
            t_server_done_ns=2,
        )
        loopback.server.put(keys.instruction(frame.vehicle), encode(reply))

    with (
        loopback.server.declare_subscriber(keys.all_of("frame"), respond),
        loopback.car.declare_subscriber(
            keys.instruction("car-1"),
            lambda s: answers.put(decode_as(s.payload.to_bytes(), Instruction)),
        ),
    ):
        publisher = loopback.car.declare_publisher(keys.frame("car-1"))
        assert wait_until(lambda: has_subscribers(publisher))
        frame = Frame(
            vehicle="car-1", seq=7, t_capture_ns=123_456, width=4, height=2, image=b"\xff\xd8x"
        )
        publisher.put(encode(frame))
        answer = answers.get(timeout=5)
        undeclare(publisher)

    assert frames_seen == [frame]
    assert (answer.frame_seq, answer.t_capture_ns) == (7, 123_456)
    assert answer.command is Command.LEFT
