"""Frames in flight against a real server that drops superseded frames: every answer frees
the slots of the frames before it, so `--inflight K` does not leak slots until max age
(docs/protocol.md, "Frames in flight")."""

from __future__ import annotations

import time

from advisor_server import AdvisorServer, ServerConfig
from tests.advisor_server.conftest import FakeBackend
from tests.conftest import Loopback, wait_until
from tests.reliability.conftest import FastCar

MODEL_S = 0.3  # the backend's answer time: frames sent at 10 Hz pile up behind it


def test_dropped_frames_do_not_hold_inflight_slots(loopback: Loopback) -> None:
    config = ServerConfig(backend="oracle", session=loopback.server_config, http=None)
    server = AdvisorServer(config, FakeBackend(delay_s=MODEL_S), loopback.server)
    server.start()
    car = FastCar(loopback.car, "car-1", max_age_s=30.0, inflight=3, advise_hz=10.0)
    try:
        car.start()
        time.sleep(2.0)
        car.camera.stalled = True  # no new frame, so nothing more is sent
        # What the server still holds is answered within two model times; the frames it
        # dropped must not keep counting for the 30 s max age.
        drained = wait_until(lambda: car.loop.cache.unanswered() == 0, timeout_s=3.0)
        waiting = car.loop.cache.unanswered()
    finally:
        car.close()
        server.stop()
    superseded = server.stats.frames_dropped.get(reason="superseded")
    print(f"answers {car.loop.cache.accepted}, superseded {superseded}, left waiting {waiting}")
    assert superseded >= 1  # the server did drop frames it never answered
    assert drained, f"{waiting} frames still counted in flight"
