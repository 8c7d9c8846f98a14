"""One-way latency of a 40 KB JPEG frame: codriver over zenoh vs raw zenoh vs HTTP (FastAPI).

(a) Frame build + encode + zenoh put -> receive + decode, (b) zenoh put of the same JPEG bytes,
(c) HTTP POST of the same JPEG to a FastAPI endpoint served by uvicorn, all on 127.0.0.1.
Each message is sent after the previous one arrived, so the figures are latency, not throughput.

    python -m bench.transport [--count 2000] [--json]
"""

from __future__ import annotations

import argparse
import threading
import time
from collections.abc import Callable

import httpx
import numpy as np
import uvicorn
import zenoh
from fastapi import FastAPI, Request

from bench.report import add_json_flag, emit_json, percentiles_ms, print_table
from shared import (
    Frame,
    Keys,
    SessionConfig,
    decode_as,
    encode,
    encode_jpeg,
    has_subscribers,
    open_session,
    undeclare,
)
from tests.conftest import free_tcp_port, wait_until

TARGET_JPEG_BYTES = 40_000
WARMUP = 50


def make_jpeg(target_bytes: int = TARGET_JPEG_BYTES) -> bytes:
    """A camera-like 640x480 JPEG near `target_bytes`: smooth gradients plus sensor noise."""
    rng = np.random.default_rng(0)
    y, x = np.mgrid[0:480, 0:640]
    image = np.stack([x * 255 / 640, y * 255 / 480, (x + y) * 255 / 1120], axis=-1)
    image = np.clip(image + rng.normal(0, 12, image.shape), 0, 255).astype(np.uint8)
    best = b""
    for quality in range(95, 5, -5):
        best = encode_jpeg(image, quality)
        if len(best) <= target_bytes:
            break
    return best


def measure_zenoh(count: int, jpeg: bytes) -> tuple[list[int], list[int]]:
    """(a) and (b) over one session pair, alternating message by message so both see the same
    machine load; returns their one-way latencies in ns."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    keys = Keys()
    latencies: dict[str, list[int]] = {"codec": [], "raw": []}
    arrived = threading.Event()
    sent_at = [0]

    def receiver(kind: str) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            payload = sample.payload.to_bytes()
            if kind == "codec":
                decode_as(payload, Frame)
            latencies[kind].append(time.perf_counter_ns() - sent_at[0])
            arrived.set()

        return on_sample

    def send(put: Callable[[], None]) -> None:
        arrived.clear()
        sent_at[0] = time.perf_counter_ns()
        put()
        if not arrived.wait(5):
            raise RuntimeError("a message never arrived")

    server_config = SessionConfig(mode="peer", listen=(endpoint,))
    car_config = SessionConfig(mode="client", connect=(endpoint,))
    with open_session(server_config) as server, open_session(car_config) as car:
        server.declare_subscriber(keys.frame("codec"), receiver("codec"))
        server.declare_subscriber(keys.frame("raw"), receiver("raw"))
        codec_pub = car.declare_publisher(keys.frame("codec"))
        raw_pub = car.declare_publisher(keys.frame("raw"))
        if not wait_until(lambda: has_subscribers(codec_pub) and has_subscribers(raw_pub)):
            raise RuntimeError("subscribers never matched")  # fmt: skip
        for seq in range(count + WARMUP):

            def put_frame(seq: int = seq) -> None:
                frame = Frame(
                    vehicle="codec", seq=seq, t_capture_ns=time.monotonic_ns(),
                    width=640, height=480, image=jpeg,
                )  # fmt: skip
                codec_pub.put(encode(frame))

            send(put_frame)
            send(lambda: raw_pub.put(jpeg))
        undeclare(codec_pub, raw_pub)
    return latencies["codec"][WARMUP:], latencies["raw"][WARMUP:]


def measure_http(count: int, jpeg: bytes) -> list[int]:
    app = FastAPI()
    latencies: list[int] = []

    @app.post("/frame")
    async def frame(request: Request) -> dict[str, int]:
        body = await request.body()
        latencies.append(time.perf_counter_ns() - int(request.headers["x-sent-ns"]))
        return {"bytes": len(body)}

    port = free_tcp_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="error"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    if not wait_until(lambda: server.started, timeout_s=10):
        raise RuntimeError("uvicorn did not start")
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}") as client:
            for _ in range(count + WARMUP):
                headers = {"content-type": "image/jpeg", "x-sent-ns": str(time.perf_counter_ns())}
                client.post("/frame", content=jpeg, headers=headers).raise_for_status()
    finally:
        server.should_exit = True
        thread.join(10)
    return latencies[WARMUP:]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=2000, help="messages per transport")
    add_json_flag(parser)
    args = parser.parse_args()
    jpeg = make_jpeg()
    codec, raw = measure_zenoh(args.count, jpeg)
    results = {
        "codriver_zenoh": percentiles_ms(codec),
        "raw_zenoh": percentiles_ms(raw),
        "http_fastapi": percentiles_ms(measure_http(args.count, jpeg)),
    }
    a, b, c = (results[k]["p50_ms"] for k in ("codriver_zenoh", "raw_zenoh", "http_fastapi"))
    ratios = {"a_over_b": a / b, "c_over_a": c / a}
    print_table(
        f"One-way latency, {len(jpeg)} byte JPEG, {args.count} messages each, 127.0.0.1",
        ["transport", "p50 ms", "p99 ms", "mean ms"],
        [[name, r["p50_ms"], r["p99_ms"], r["mean_ms"]] for name, r in results.items()],
    )
    print_table(
        "Ratios of p50 (targets: a/b <= 1.3, c/a >= 10)",
        ["ratio", "value", "target met"],
        [
            ["a/b codriver vs raw zenoh", ratios["a_over_b"], ratios["a_over_b"] <= 1.3],
            ["c/a HTTP vs codriver", ratios["c_over_a"], ratios["c_over_a"] >= 10],
        ],
    )
    emit_json(args, {"jpeg_bytes": len(jpeg), "count": args.count, **results, **ratios})


if __name__ == "__main__":
    main()
