"""The simulated car (HallwaySim S010, 30 Hz, paced on the wall clock) drives through a real
`codriver-server` process (oracle backend) that is killed, stopped or frozen mid-drive, then
brought back on the same endpoint. The car is never restarted.

Each case checks: the loop keeps >= 99 % of its ticks on time (tolerance in conftest), the car
switches to `fallback` within max-age of the fault and never uses an instruction older than
max-age, it does not crash or stop, and `advised` resumes within 2 s of the server being back.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest

from shared import Mode
from tests.reliability.conftest import (
    MAX_AGE_S,
    MAX_GAP_S,
    ON_TIME_TOLERANCE_S,
    RestartableServer,
    SimCar,
    wait_for_mode,
)

RESUME_WITHIN_S = 2.0
OUTAGE_S = 2.5  # longer than max-age, so the car must fall back


def _fault(server: RestartableServer, kind: str) -> None:
    if kind == "sigkill":
        server.kill()
    elif kind == "sigterm":  # the listener closes cleanly: a cut link
        assert server.process is not None
        server.process.stop()
    else:  # "sigstop": the process freezes, its socket stays open: a blocked link
        server.signal(signal.SIGSTOP)


def _recover(server: RestartableServer, kind: str) -> None:
    if kind == "sigstop":
        server.signal(signal.SIGCONT)
    else:
        server.start()


@pytest.mark.parametrize("kind", ["sigkill", "sigterm", "sigstop"])
def test_car_survives_a_server_fault_and_resumes(
    server: RestartableServer, sim_car: SimCar, kind: str
) -> None:
    server.start()
    sim_car.start()
    assert wait_for_mode(sim_car, Mode.ADVISED, timeout_s=10.0) is not None, "never advised"
    time.sleep(1.0)  # a second of advised driving
    t_fault_ns = sim_car.now_ns()
    _fault(server, kind)
    time.sleep(OUTAGE_S)
    t_fallback_ns = sim_car.log.first(Mode.FALLBACK, t_fault_ns)
    t_back_ns = sim_car.now_ns()
    _recover(server, kind)
    t_ready_ns = sim_car.now_ns()
    t_advised_ns = wait_for_mode(sim_car, Mode.ADVISED, timeout_s=RESUME_WITHIN_S + 3.0)
    time.sleep(0.5)  # keep driving advised a little after the recovery
    t_end_ns = sim_car.now_ns()
    log = sim_car.log
    fraction, judged, late = log.on_time_fraction(1.0 / sim_car.rate_hz)
    loop = sim_car.loop
    print(
        f"{kind}: ticks {judged}, late {late} (> {ON_TIME_TOLERANCE_S * 1e3:.0f} ms), on time "
        f"{fraction:.2%}, strict deadline misses {loop.deadlines_missed}; fallback "
        f"{(t_fallback_ns or 0) - t_fault_ns:,} ns after the fault; advised again "
        f"{((t_advised_ns or 0) - t_ready_ns) / 1e9:.2f} s after ready (restart took "
        f"{(t_ready_ns - t_back_ns) / 1e9:.2f} s); rejected {dict(loop.cache.rejected)}"
    )
    t = np.array(log.t_ns)
    gaps_ms = np.diff(t) / 1e6
    achieved_hz = (len(t) - 1) / ((t[-1] - t[0]) / 1e9)
    worst = np.argsort(gaps_ms)[-5:]
    print(
        "  worst gaps (ms after the fault: gap ms):",
        [(round((t[i] - t_fault_ns) / 1e6), round(float(gaps_ms[i]), 1)) for i in worst],
        f"achieved {achieved_hz:.1f} Hz; load {Path('/proc/loadavg').read_text().split()[:3]}",
    )
    assert sim_car.error is None, sim_car.error
    assert fraction >= 0.99, (judged, late)
    assert gaps_ms.max() < MAX_GAP_S * 1e3  # never blocked
    assert achieved_hz >= 0.75 * sim_car.rate_hz  # as tests/car/test_end_to_end.py allows
    assert t_fallback_ns is not None, "never fell back"
    # The held instruction answers a frame captured before the fault, so it expires at most
    # max-age after it; the first tick after that (one period, plus the tolerance) falls back.
    limit_ns = (MAX_AGE_S + 1.0 / sim_car.rate_hz + ON_TIME_TOLERANCE_S) * 1e9
    assert t_fallback_ns - t_fault_ns <= limit_ns
    assert t_advised_ns is not None, "advised never resumed"
    assert (t_advised_ns - t_ready_ns) / 1e9 <= RESUME_WITHIN_S
    # Never stale: every advised tick used an instruction at most max-age old.
    advised_ages = [a for m, a in zip(log.modes, log.ages_s, strict=True) if m is Mode.ADVISED]
    assert advised_ages and max(a for a in advised_ages if a is not None) <= MAX_AGE_S
    assert loop.ticks_by_mode[Mode.STOPPED] == 0  # the watchdog never had a reason to stop
    assert sim_car.episodes == 1 and server.process is not None and server.process.alive()
    assert t_end_ns > t_advised_ns
