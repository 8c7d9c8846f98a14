"""The control loop driven by tick() on an injected clock: modes, limits, advising, telemetry."""

from __future__ import annotations

import itertools
import threading
from dataclasses import replace
from typing import Any

import pytest

from phone_side.car.control_loop import ControlLoop, TickReport, apply_limits
from phone_side.car.settings import DriveSettings
from shared import Command, Control, ControlAction, ManualClock, Mode, encode
from tests.car.helpers import (
    VEHICLE,
    FakeCamera,
    FakeLink,
    FakePolicy,
    RecordingActuator,
    instruction_for,
)

TICK_S = 1 / 30


class Rig:
    def __init__(self, probs: tuple[float, float, float] | None = None, **config: Any) -> None:
        self.clock = ManualClock(1_000_000_000)
        self.camera = FakeCamera(self.clock)
        self.actuator = RecordingActuator()
        self.policy = FakePolicy(probs=probs)
        self.link = FakeLink()
        self.loop = ControlLoop(
            DriveSettings(**config),
            vehicle=VEHICLE,
            camera=self.camera,
            actuator=self.actuator,
            policy=self.policy,
            clock=self.clock,
            link=self.link,
        )

    def tick(self, capture: bool = True) -> TickReport:
        if capture:
            self.camera.capture()
        report = self.loop.tick()
        self.clock.advance_s(TICK_S)
        return report


def test_fallback_without_advice_then_advised_then_fallback_when_stale() -> None:
    rig = Rig(max_age_s=0.5, fallback_throttle_scale=0.5, wait_ends="clear")  # no first wait
    report = rig.tick()
    assert report.decision.mode is Mode.FALLBACK
    assert report.decision.throttle == pytest.approx(0.4)  # 0.8 scaled by 0.5
    assert rig.link.frames, "the first frame goes to the advisor at once"
    rig.link.answer(rig.link.frames[0], Command.RIGHT)
    report = rig.tick()
    assert report.decision.mode is Mode.ADVISED
    assert report.decision.command is Command.RIGHT
    assert report.decision.steering == pytest.approx(0.5)
    assert report.decision.throttle == pytest.approx(0.8)
    assert report.instruction_age_s == pytest.approx(TICK_S, abs=1e-6)
    rig.link.busy = True  # no more answers: the instruction goes stale
    modes = [rig.tick().decision.mode for _ in range(20)]
    assert modes[-1] is Mode.FALLBACK
    assert rig.policy.calls[-1] is None


def test_the_loop_slows_down_as_the_advice_it_holds_ages() -> None:
    rig = Rig(max_age_s=2.0, full_speed_age_s=0.5, advise_hz=0.5)
    rig.tick()
    rig.link.answer(rig.link.frames[0], Command.LEFT)
    ages_and_throttles = [(r.instruction_age_s, r.decision.throttle) for r in
                          (rig.tick() for _ in range(45))]  # fmt: skip
    for age_s, throttle in ages_and_throttles:
        assert age_s is not None
        assert throttle == pytest.approx(0.8 * min(1.0, 0.5 / age_s))
    assert ages_and_throttles[-1][1] < 0.3  # 1.5 s old: a third of full speed


def test_advise_rate_and_inflight_limits() -> None:
    rig = Rig(advise_hz=10.0, idle_advise_hz=10.0, inflight=1, max_age_s=0.5)
    for _ in range(30):  # one second, nobody answers
        rig.tick()
    # One frame in flight; once it is older than max age it stops counting, so another goes.
    assert 2 <= len(rig.link.frames) <= 3
    rig = Rig(advise_hz=10.0, idle_advise_hz=10.0, inflight=2, max_age_s=2.0)
    answered = 0
    for _ in range(30):
        rig.tick()
        for job in rig.link.frames[answered:]:
            rig.link.answer(job)
        answered = len(rig.link.frames)
    sent = len(rig.link.frames)
    assert 9 <= sent <= 11  # 10 Hz when answered
    seqs = [job.seq for job in rig.link.frames]
    assert seqs == sorted(set(seqs))


def test_same_camera_frame_is_not_sent_twice() -> None:
    rig = Rig(advise_hz=30.0, inflight=5)
    rig.tick()
    for _ in range(5):
        rig.tick(capture=False)
    assert len(rig.link.frames) == 1


def test_busy_publisher_is_counted_and_nothing_registered() -> None:
    rig = Rig()
    rig.link.busy = True
    rig.tick()
    assert rig.loop.publisher_busy == 1
    assert rig.loop.cache.unanswered() == 0


def test_throttle_cap_and_limits() -> None:
    settings = DriveSettings(max_throttle=0.3, fallback_throttle_scale=0.5)
    assert apply_limits(2.0, 5.0, mode=Mode.ADVISED, settings=settings) == (1.0, 0.3)
    assert apply_limits(-2.0, 0.4, mode=Mode.FALLBACK, settings=settings) == (-1.0, 0.2)
    assert apply_limits(0.5, 1.0, mode=Mode.STOPPED, settings=settings) == (0.0, 0.0)


def test_older_advice_drives_slower() -> None:
    settings = DriveSettings(full_speed_age_s=1.5, fallback_throttle_scale=0.5)
    assert apply_limits(0.0, 0.6, mode=Mode.ADVISED, settings=settings, age_s=1.0) == (0.0, 0.6)
    assert apply_limits(0.0, 0.6, mode=Mode.ADVISED, settings=settings, age_s=3.0) == (0.0, 0.3)
    # Fallback has its own scale; the age of advice no longer held does not count.
    assert apply_limits(0.0, 0.6, mode=Mode.FALLBACK, settings=settings, age_s=3.0) == (0.0, 0.3)
    with pytest.raises(ValueError, match="--full-speed-age"):
        DriveSettings(full_speed_age_s=0.0)


def test_telemetry_rate_and_content() -> None:
    rig = Rig(telemetry_hz=5.0)
    for _ in range(30):
        rig.tick()
    assert 5 <= len(rig.link.telemetry) <= 6
    last = rig.link.telemetry[-1]
    assert last.vehicle == VEHICLE and last.mode is Mode.FALLBACK
    assert last.loop_hz == pytest.approx(30.0, rel=0.05)
    assert last.command is Command.MIDDLE


def test_stop_and_resume_controls() -> None:
    rig = Rig()
    rig.tick()
    rig.link.controls.append(encode(Control(vehicle=VEHICLE, action=ControlAction.STOP)))
    report = rig.tick()
    assert report.decision.mode is Mode.STOPPED and rig.actuator.applied[-1] == (0.0, 0.0)
    rig.link.controls.append(encode(Control(vehicle="car-2", action=ControlAction.RESUME)))
    rig.link.controls.append(b"junk")
    assert rig.tick().decision.mode is Mode.STOPPED
    assert rig.loop.controls_rejected == 2
    rig.link.controls.append(encode(Control(vehicle=VEHICLE, action=ControlAction.RESUME)))
    assert rig.tick().decision.mode is Mode.FALLBACK


def test_camera_stall_stops_and_recovery_resumes() -> None:
    rig = Rig(camera_stall_s=0.2)
    assert rig.tick(capture=False).decision.mode is Mode.STOPPED  # no frame yet
    rig.tick()
    modes = [rig.tick(capture=False).decision.mode for _ in range(10)]
    assert modes[0] is Mode.FALLBACK and modes[-1] is Mode.STOPPED
    assert rig.tick().decision.mode is Mode.FALLBACK


def test_forged_flood_changes_nothing() -> None:
    rig = Rig()
    rig.tick()
    job = rig.link.frames[0]
    for seq in range(200):
        rig.link.instructions.append(encode(instruction_for(seq + 100, job.t_capture_ns)))
        rig.link.instructions.append(encode(instruction_for(job.seq, job.t_capture_ns + 1)))
    assert rig.tick().decision.mode is Mode.FALLBACK
    assert rig.loop.cache.rejected["unknown_frame"] == 400


def test_run_paces_ticks_and_stops() -> None:
    rig = Rig(rate_hz=100.0)
    rig.camera.capture()
    stop = threading.Event()
    ran = rig.loop.run(stop, max_ticks=10)
    assert ran == 10 and rig.loop.ticks == 10


def test_frames_carry_the_camera_geometry_of_the_policys_profile() -> None:
    from phone_side.car.advisor_link import frame_message
    from phone_side.car.camera_profiles import get_profile
    from shared import Frame, decode

    rig = Rig()
    rig.tick()
    assert rig.link.frames[0].camera is None  # a policy without a camera profile: none sent
    rig.policy.profile = get_profile("iphone")  # type: ignore[attr-defined]  # the fake gains one
    rig.loop = ControlLoop(
        DriveSettings(camera_height_m=0.21, camera_pitch_deg=-9.0), vehicle=VEHICLE,
        camera=rig.camera, actuator=rig.actuator, policy=rig.policy, clock=rig.clock,
        link=rig.link,
    )  # fmt: skip
    rig.tick()
    job = rig.link.frames[-1]
    assert job.camera == {"hfov_deg": 101.0, "height_m": 0.21, "pitch_deg": -9.0}
    wire = decode(encode(frame_message(VEHICLE, job, 80)))
    assert isinstance(wire, Frame) and wire.camera == job.camera


DECISION = (0.5, 0.1, 0.4)  # the class head sees an obstacle: LEFT or RIGHT
NO_DECISION = (0.05, 0.9, 0.05)


def test_a_decision_ahead_without_usable_advice_slows_the_car() -> None:
    # max age 2 s: before an answer the creep is 2 m per 2 s at most, not the limit here
    rig = Rig(DECISION, wait_throttle_scale=0.25, fallback_throttle_scale=1.0, max_age_s=2.0)
    rig.policy.steering[Command.MIDDLE] = 0.1
    report = rig.tick()
    assert report.decision.decision_ahead and report.decision.mode is Mode.FALLBACK
    assert report.decision.throttle == pytest.approx(0.2)  # 0.8 x 0.25
    # it keeps to its lane (V's MIDDLE row) rather than commit to a side unadvised
    assert report.decision.command is Command.MIDDLE and report.decision.steering == 0.1
    rig.link.answer(rig.link.frames[0], Command.RIGHT)
    report = rig.tick()
    assert report.decision.throttle == pytest.approx(0.8), "advised: full speed"
    assert report.decision.command is Command.RIGHT and report.decision.steering == 0.5
    rig = Rig(NO_DECISION, wait_throttle_scale=0.25, wait_ends="clear")  # no first wait
    report = rig.tick()
    assert not report.decision.decision_ahead
    assert report.decision.throttle == pytest.approx(0.8), "nothing to decide: full speed"
    rig = Rig(DECISION, wait_throttle_scale=0.25, advise_hz=0.0)
    report = rig.tick()
    assert report.decision.decision_ahead
    assert report.decision.throttle == pytest.approx(0.8), "no advisor to wait for"


@pytest.mark.parametrize(("advice_reach_m", "wait_reach_m"), [(2.0, 3.0), (3.0, 2.0)])
def test_waiting_on_a_slow_advisor_drives_no_farther_than_the_reach_per_answer(
    advice_reach_m: float, wait_reach_m: float
) -> None:
    """The nearer of the two reaches caps the creep: 2 m per answer's time here."""
    rig = Rig(DECISION, wait_throttle_scale=1.0, advice_reach_m=advice_reach_m,
              wait_reach_m=wait_reach_m, full_throttle_speed_mps=1.0, max_age_s=12.0)  # fmt: skip
    before = rig.tick()  # no answer yet: it may take up to max age, 2 m per 12 s
    assert before.decision.throttle == pytest.approx(2.0 / 12.0, rel=0.01)
    rig.clock.advance_s(8.0)  # the first answer takes 8 s
    rig.link.answer(rig.link.frames[0], Command.RIGHT, valid_for_m=0.0)
    rig.tick()
    report = rig.tick()  # the answer is passed already: waiting for the next
    assert report.decision.mode is Mode.FALLBACK
    assert report.decision.throttle == pytest.approx(0.25, rel=0.01)  # 2 m per 8 s at 1 m/s


def test_an_advisor_that_never_answers_leaves_the_car_standing_short_of_the_decision() -> None:
    rig = Rig(DECISION, wait_throttle_scale=1.0, wait_reach_m=1.0, full_throttle_speed_mps=1.0,
              max_age_s=4.0)  # fmt: skip  # no answer yet: 1 m per 4 s (max age)
    lag_m = 3 * 0.8 * TICK_S  # the odometer lags the command: up to three ticks at most speed
    throttles = [rig.tick().decision.throttle for _ in range(300)]  # 10 s, no answer
    assert throttles[0] == pytest.approx(0.25) and throttles[-1] == 0.0
    assert 1.0 <= rig.loop.odometer.distance_m() < 1.0 + lag_m
    job = rig.link.frames[-1]  # taken where the car stands
    frame_m = rig.loop.cache.sent.odometer_at(job.seq, job.t_capture_ns)
    rig.link.answer(job, Command.RIGHT, valid_for_m=0.0)  # holds to here: the wait goes on
    decisions = [rig.tick().decision for _ in range(300)]
    assert decisions[-1].waiting and decisions[-1].throttle == 0.0
    assert frame_m + 1.0 <= rig.loop.odometer.distance_m() < frame_m + 1.0 + lag_m, (
        "the reach past the newest answer's frame, then none"
    )


@pytest.mark.parametrize("wait_ends", ["clear", "advice"])
def test_with_wait_ends_advice_a_drive_begins_waiting_and_a_wait_outlasts_a_flicker(
    wait_ends: str,
) -> None:
    rig = Rig(DECISION, wait_throttle_scale=1.0, max_age_s=4.0, wait_ends=wait_ends)
    assert rig.tick().decision.waiting
    rig.policy.probs = NO_DECISION  # glare: the class head loses the obstacle for 2 s
    flicker = [rig.tick().decision for _ in range(60)]
    if wait_ends == "clear":
        assert not flicker[0].waiting and flicker[0].throttle == pytest.approx(0.8)
        return
    assert all(d.waiting and d.throttle < 0.3 for d in flicker), "it creeps on"
    sent = len(rig.link.frames)
    rig.tick()
    rig.link.answer(rig.link.frames[-1], Command.MIDDLE)
    after = rig.tick().decision
    assert after.mode is Mode.ADVISED and not after.waiting, "advice ends the wait"
    assert sent >= 8, "frames go at the decision rate while it waits (1 a second if idle)"
    rig = Rig(NO_DECISION, max_age_s=4.0, wait_ends=wait_ends)  # nothing seen, nobody answers
    decisions = [rig.tick().decision for _ in range(150)]  # 5 s: past one answer's time
    assert all(d.waiting for d in decisions[:100]), "a drive begins as a wait"
    assert decisions[-1].throttle == pytest.approx(0.8) and not decisions[-1].waiting
    rig.loop.reset()
    assert rig.tick().decision.waiting, "and so does each simulated episode"
    headless = Rig(max_age_s=4.0, wait_ends=wait_ends).tick().decision
    assert not headless.waiting, "a policy without a class head never waits"


def test_the_car_drives_past_advice_by_its_odometer_and_drops_it() -> None:
    rig = Rig(DECISION, max_age_s=30.0, full_throttle_speed_mps=1.0)  # dead reckoning
    rig.tick()
    rig.link.answer(rig.link.frames[0], Command.RIGHT, valid_for_m=0.5)
    modes = [rig.tick().decision.mode for _ in range(30)]  # 1 s at 0.8 m/s
    assert modes[0] is Mode.ADVISED
    assert modes[-1] is Mode.FALLBACK, "0.8 m driven: the 0.5 m answer no longer holds"
    assert 0.5 < rig.loop.odometer.distance_m() < 0.8  # then it waited, slower


@pytest.mark.parametrize("next_decision", ["use", "wait"])
def test_an_answer_naming_the_next_decision_drives_on_past_the_first(next_decision: str) -> None:
    rig = Rig(DECISION, max_age_s=30.0, full_throttle_speed_mps=1.0, next_decision=next_decision)
    rig.tick()
    job = rig.link.frames[0]
    answer = instruction_for(job.seq, job.t_capture_ns, Command.RIGHT, valid_for_m=0.5)
    rig.link.instructions.append(
        encode(replace(answer, then_command=Command.LEFT, then_valid_for_m=5.0))
    )
    decisions = [rig.tick().decision for _ in range(30)]  # 0.8 m: past the first command
    assert decisions[0].command is Command.RIGHT
    if next_decision == "use":
        assert all(d.mode is Mode.ADVISED for d in decisions), "no wait between the two"
        assert decisions[-1].command is Command.LEFT
        assert decisions[-1].throttle == pytest.approx(0.8)
    else:
        assert decisions[-1].mode is Mode.FALLBACK and decisions[-1].waiting, "a fresh answer"


def test_answers_that_disagree_on_the_next_decision_make_the_car_wait() -> None:
    rig = Rig(
        DECISION, max_age_s=30.0, full_throttle_speed_mps=1.0, next_decision="use",
        next_agreement=0.67,
    )  # fmt: skip
    for _ in range(90):  # the second frame goes 1.5 s after the first (30 s / 20 in flight)
        if len(rig.link.frames) == 2:
            break
        rig.tick()
    for job, then_command in zip(rig.link.frames[:2], (Command.LEFT, Command.RIGHT), strict=True):
        answer = instruction_for(job.seq, job.t_capture_ns, Command.RIGHT, valid_for_m=0.5)
        rig.link.instructions.append(
            encode(replace(answer, then_command=then_command, then_valid_for_m=5.0))
        )
    decisions = [rig.tick().decision for _ in range(30)]  # 0.8 m: past the first command
    assert decisions[0].command is Command.RIGHT and decisions[0].mode is Mode.ADVISED
    assert decisions[-1].mode is Mode.FALLBACK and decisions[-1].waiting, "one each: no side"


def test_the_advisor_is_asked_seldom_where_no_decision_is_ahead() -> None:
    sent = {}
    for name, probs in (("decision", DECISION), ("none", NO_DECISION)):
        rig = Rig(probs, advise_hz=10.0, idle_advise_hz=1.0, inflight=50, max_age_s=2.0,
                  wait_ends="clear")  # fmt: skip  # a drive's first wait asks at the decision rate
        for _ in range(60):  # two seconds
            rig.tick()
        sent[name] = len(rig.link.frames)
    assert 19 <= sent["decision"] <= 21
    assert 2 <= sent["none"] <= 3


def test_frames_in_flight_are_spread_over_the_answer_time() -> None:
    rig = Rig(DECISION, advise_hz=10.0, inflight=4, max_age_s=30.0)
    rig.tick()
    rig.clock.advance_s(2.0)
    rig.link.answer(rig.link.frames[0], None)  # answers take 2 s: 4 in flight, one per 0.5 s
    before = len(rig.link.frames)
    for _ in range(60):
        rig.tick()
    sent = rig.link.frames[before:]
    assert 3 <= len(sent) <= 5
    gaps_s = [(b.t_capture_ns - a.t_capture_ns) / 1e9 for a, b in itertools.pairwise(sent)]
    assert min(gaps_s) >= 0.5 - TICK_S, f"frames went in a burst: {gaps_s}"


def test_before_any_answer_frames_in_flight_are_spread_over_max_age() -> None:
    rig = Rig(DECISION, advise_hz=10.0, inflight=4, max_age_s=8.0)
    for _ in range(150):  # five seconds, nobody answers yet: one frame per 8 s / 4
        rig.tick()
    gaps_s = [(b.t_capture_ns - a.t_capture_ns) / 1e9
              for a, b in itertools.pairwise(rig.link.frames)]  # fmt: skip
    assert len(rig.link.frames) == 3 and min(gaps_s) >= 2.0 - TICK_S, gaps_s
    rig.link.answer(rig.link.frames[-1], None)
    rig.tick()
    assert rig.loop.cache.answer_latency_ns is not None
    rig.loop.reset()  # a new episode does not know how long answers take: it replays alone
    assert rig.loop.cache.answer_latency_ns is None


def _right_then_middle(rig: Rig) -> TickReport:
    """Answer RIGHT to the first frame, then MIDDLE (a misreading of the same obstacle) to the
    next one sent; the tick after that."""
    rig.tick()
    rig.link.answer(rig.link.frames[-1], Command.RIGHT)
    assert rig.tick().decision.command is Command.RIGHT
    for _ in range(300):  # 10 s of ticks at most, until the next frame is sent
        if len(rig.link.frames) >= 2:
            break
        rig.tick()
    assert len(rig.link.frames) == 2
    rig.link.answer(rig.link.frames[-1], Command.MIDDLE)
    return rig.tick()


@pytest.mark.parametrize("middle_ahead", ["keep-side", "follow"])
def test_a_middle_while_the_obstacle_is_still_seen_keeps_the_side(middle_ahead: str) -> None:
    rig = Rig(
        DECISION, max_age_s=30.0, advice_reach_m=2.0, middle_ahead=middle_ahead,
        first_command="newest",  # the newest answer's command, MIDDLE, is the one in use
    )  # fmt: skip
    report = _right_then_middle(rig)
    assert report.decision.mode is Mode.ADVISED and report.held is not None
    assert report.held.command is Command.MIDDLE
    kept = Command.RIGHT if middle_ahead == "keep-side" else Command.MIDDLE
    assert report.decision.command is kept
    assert report.decision.steering == rig.policy.steering[kept]
    rig.policy.probs = NO_DECISION  # the obstacle is out of sight: MIDDLE is obeyed
    assert rig.tick().decision.command is Command.MIDDLE
    rig.policy.probs = DECISION
    for _ in range(120):  # 4 s at 0.8 m/s: past the side's 2 m reach; MIDDLE still fresh
        sent = len(rig.link.frames)
        rig.tick()
        if len(rig.link.frames) > sent:
            rig.link.answer(rig.link.frames[-1], Command.MIDDLE)
    assert rig.loop.cache.side(rig.loop.odometer.distance_m()) is None
    assert rig.tick().decision.command is Command.MIDDLE


def test_by_default_the_answers_vote_on_the_command_in_use() -> None:
    """A RIGHT, then a MIDDLE for the same obstacle: one vote each, so the car waits in its lane
    (`--first-command vote`) rather than take either answer alone."""
    rig = Rig(DECISION, max_age_s=30.0, advice_reach_m=2.0)
    report = _right_then_middle(rig)
    assert report.held is None and report.decision.waiting
    assert report.decision.mode is Mode.FALLBACK
