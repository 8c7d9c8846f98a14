"""The car's control loop, in openpilot's controlsd shape.

The constructor wires inputs and outputs; `update()` reads (newest camera frame, instructions
and controls the link already holds); `step()` computes (policy, mode, safety limits) with no
I/O; `publish()` writes (actuator, frame hand-off to the advisor, telemetry).
`tick()` is one read-compute-write; `run()` paces ticks in real time with a RateKeeper. Each
tick's report carries what a drive log needs (the new frame, the advice in use, the answers
and telemetry of the tick), so a log (MCAP, a live view) is a tick hook and costs nothing when
there is none; the recorders are such hooks too.

Two ways to drive it: `run()` on the wall clock, or `tick()` called by an evaluation with an
injected clock (simulation time) and no sleeping. Every freshness judgement (instruction age,
camera stall, advise and telemetry schedules) uses the injected clock, so both behave alike.
Nothing on the tick path waits on the network, the advisor, the disk or a log handler.

Advice is aged by distance too (docs/car.md, "A slow advisor"): the odometer says how far the
car drove since each frame's capture, and an instruction stops being used once the car drove
past where it holds. The policy's class head says when a decision is ahead: there the car asks
the advisor at the full advise rate and, holding nothing usable, creeps in its lane, no farther
than the reach in one answer's time (down to a stop for a very slow advisor); elsewhere it asks
seldom and drives at speed. An advisor's MIDDLE while the class head still sees the obstacle
does not undo the side it chose for it while that answer holds (`--middle-ahead`).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from phone_side.car.actuators import Actuator
from phone_side.car.advisor_link import FrameJob
from phone_side.car.cameras import Camera, CameraFrame
from phone_side.car.instruction_cache import Held, InstructionCache
from phone_side.car.odometry import DeadReckoning, Odometer
from phone_side.car.rate import RateKeeper, RateMeter
from phone_side.car.settings import DriveSettings
from phone_side.car.watchdog import HangGuard, Watchdog
from shared import (
    Clock,
    Command,
    Control,
    ControlAction,
    Instruction,
    Mode,
    ProtocolError,
    Telemetry,
    decode_as,
)

log = logging.getLogger(__name__)


class Action(Protocol):
    @property
    def steering(self) -> float: ...
    @property
    def throttle(self) -> float: ...
    @property
    def command(self) -> Command: ...


class Policy(Protocol):
    """What the loop needs of a policy (DrivingPolicy, OnnxPolicy, teleop, fakes)."""

    def act(self, image_rgb: np.ndarray, instruction: Command | None) -> Action: ...


@runtime_checkable
class SplitPolicy(Protocol):
    """A policy whose preprocessing can be timed apart from the network."""

    def preprocess(self, image_rgb: np.ndarray) -> np.ndarray: ...
    def act_preprocessed(self, input_rgb: np.ndarray, instruction: Command | None) -> Action: ...


class Link(Protocol):
    """The advisor link as the loop sees it (phone_side.car.advisor_link.ZenohLink, or an
    evaluation's in-process stand-in). Every method returns at once."""

    def offer_frame(self, job: FrameJob) -> bool: ...
    def offer_telemetry(self, telemetry: Telemetry) -> None: ...
    def poll_instructions(self) -> list[bytes]: ...
    def poll_controls(self) -> list[bytes]: ...


@dataclass(frozen=True, slots=True)
class Inputs:
    now_ns: int
    frame: CameraFrame | None
    held: Held | None
    instruction_age_s: float | None  # of `held` at now_ns; None when nothing is held
    odometer_m: float = 0.0
    answers: tuple[Instruction, ...] = ()  # the advisor's answers accepted this tick


@dataclass(frozen=True, slots=True)
class Decision:
    mode: Mode
    steering: float
    throttle: float
    command: Command | None  # the row of V the policy used; None when stopped
    stop_reasons: tuple[str, ...] = ()
    decision_ahead: bool = False  # the policy's class head sees a LEFT / RIGHT decision
    waiting: bool = False  # a decision is ahead with no usable advice: the car creeps in lane


@dataclass(frozen=True, slots=True)
class TickTimes:
    preprocess_ns: int
    policy_ns: int
    total_ns: int


@dataclass(frozen=True, slots=True)
class TickReport:
    t_ns: int
    decision: Decision
    instruction_age_s: float | None
    times: TickTimes
    frame: CameraFrame | None = None  # the frame this tick drove on, when it is new this tick
    held: Held | None = None  # the advice in use
    odometer_m: float = 0.0
    answers: tuple[Instruction, ...] = ()  # the advisor's answers accepted this tick
    telemetry: Telemetry | None = None  # the telemetry message sent this tick


def class_probs(action: Action) -> tuple[float, float, float] | None:
    """p over (LEFT, MIDDLE, RIGHT) from the policy's class head; None without one (teleop,
    fakes)."""
    return getattr(action, "probs", None)


def decision_ahead(action: Action, threshold: float) -> bool:
    """The class head gives LEFT + RIGHT at least `threshold` (a policy without one: never)."""
    probs = class_probs(action)
    return probs is not None and probs[0] + probs[2] >= threshold


def value_row(action: Action, command: Command) -> tuple[float, float, Command]:
    """Steering and throttle from V's row for `command` (a policy without V: its own)."""
    values = getattr(action, "values", None)
    if values is None:
        return action.steering, action.throttle, action.command
    steering, throttle = values[command.row]
    return steering, throttle, command


def apply_limits(
    steering: float,
    throttle: float,
    *,
    mode: Mode,
    settings: DriveSettings,
    age_s: float | None = None,
    waiting: bool = False,
) -> tuple[float, float]:
    """Safety limits: clamp both, scale throttle without usable advice (by the wait scale when
    `waiting`: a decision is ahead) or by the advice's age (`age_s`, when advised), cap it,
    zero when stopped."""
    if mode is Mode.STOPPED:
        return 0.0, 0.0
    steering = min(1.0, max(-1.0, steering))
    throttle = min(1.0, max(0.0, throttle))
    if mode is Mode.FALLBACK:
        throttle *= settings.wait_throttle_scale if waiting else settings.fallback_throttle_scale
    full_speed_age_s = settings.full_speed_age_s
    if (
        mode is Mode.ADVISED
        and full_speed_age_s is not None
        and age_s is not None
        and age_s > full_speed_age_s
    ):
        throttle *= full_speed_age_s / age_s
    return steering, min(throttle, settings.max_throttle)


class ControlLoop:
    """`stepped`: the platform's world advances one tick per command (a simulator); it sets
    the missed-deadline stop's default (DriveSettings.missed_deadlines_limit)."""

    def __init__(
        self,
        settings: DriveSettings,
        *,
        vehicle: str,
        camera: Camera,
        actuator: Actuator,
        policy: Policy,
        clock: Clock,
        link: Link | None = None,
        odometer: Odometer | None = None,
        stepped: bool = False,
    ) -> None:
        self.settings = settings
        self.vehicle = vehicle
        self.camera = camera
        self.actuator = actuator
        self.policy = policy
        profile = getattr(policy, "profile", None)  # a trained policy knows its camera
        self._camera_geometry = (
            profile.geometry(settings.camera_height_m, settings.camera_pitch_deg)
            if profile is not None
            else None
        )
        self.clock = clock
        self.link = link
        self.odometer = odometer or DeadReckoning(settings.full_throttle_speed_mps)
        self._split_policy = policy if isinstance(policy, SplitPolicy) else None
        self.cache = InstructionCache(
            vehicle, clock, max_age_s=settings.max_age_s, reach_m=settings.advice_reach_m,
            max_send_hz=settings.rate_hz, use_then=settings.next_decision == "use",
            agreement=settings.next_agreement, vote_first=settings.first_command == "vote",
        )  # fmt: skip
        self.watchdog = Watchdog(
            max_missed_deadlines=settings.missed_deadlines_limit(stepped=stepped),
            camera_stall_s=settings.camera_stall_s,
        )
        self.rate = RateMeter(window=round(settings.rate_hz))
        self._tick_ns = round(1e9 / settings.rate_hz)
        self._advise_ns = round(1e9 / settings.advise_hz) if settings.advise_hz > 0 else 0
        self._idle_advise_ns = max(self._advise_ns, round(1e9 / settings.idle_advise_hz))
        self._telemetry_ns = round(1e9 / settings.telemetry_hz)
        self._last_advised_ns: int | None = None  # when the last frame went to the advisor
        self._waiting_from_m: float | None = None  # the creep's start (odometer), while waiting
        self._ahead_ns: int | None = None  # the class head last saw a decision (or the drive began)
        self._next_telemetry_ns = 0
        self._seq = 0
        self._last_sent_index = -1
        self._last_reported_index = -1
        self.mode: Mode | None = None
        self.last: TickReport | None = None
        self.ticks = 0
        self.frames_offered = 0
        self.publisher_busy = 0
        self.controls_rejected = 0
        self.deadlines_missed = 0
        self.ticks_by_mode = {mode: 0 for mode in Mode}

    def reset(self) -> None:
        """Start a new episode: forget the instruction in use and the frames sent (answers to
        them are then unknown), keep the frame sequence increasing, keep latched stops."""
        self.cache.clear()
        self.rate.reset()
        self._waiting_from_m = None
        self._ahead_ns = None
        self._last_sent_index = -1
        self._last_reported_index = -1

    # -- read ---------------------------------------------------------------------------------
    def update(self) -> Inputs:
        answers: list[Instruction] = []
        if self.link is not None:
            for payload in self.link.poll_instructions():
                accepted = self.cache.offer_payload(payload)
                if accepted is not None:
                    answers.append(accepted)
            for payload in self.link.poll_controls():
                self._handle_control(payload)
        frame = self.camera.latest()
        now_ns = self.clock.now_ns()  # after the frame, so no frame is newer than now
        # The frame was taken within a tick: at the car's 1 m/s, at most 3 cm before this.
        odometer_m = self.odometer.distance_m()
        held = self.cache.current(odometer_m)
        age_s = None if held is None else held.age_ns(now_ns) / 1e9
        return Inputs(
            now_ns=now_ns, frame=frame, held=held, instruction_age_s=age_s, odometer_m=odometer_m,
            answers=tuple(answers),
        )  # fmt: skip

    def _handle_control(self, payload: bytes) -> None:
        try:
            control = decode_as(payload, Control)
        except ProtocolError as err:
            self.controls_rejected += 1
            log.debug("control dropped: %s", err)
            return
        if control.vehicle != self.vehicle:
            self.controls_rejected += 1
            return
        if control.action is ControlAction.STOP:
            self.watchdog.stop(control.reason)
        else:
            self.watchdog.resume()

    # -- compute ------------------------------------------------------------------------------
    def step(self, inputs: Inputs) -> tuple[Decision, TickTimes]:
        """Policy and safety for one tick; times are the preprocess and policy parts."""
        t_start_ns = time.perf_counter_ns()
        frame = inputs.frame
        self.watchdog.note_camera(inputs.now_ns, None if frame is None else frame.t_capture_ns)
        if self.watchdog.stopped or frame is None:
            stopped = Decision(Mode.STOPPED, 0.0, 0.0, None, self.watchdog.reasons)
            return stopped, TickTimes(0, 0, time.perf_counter_ns() - t_start_ns)
        instruction = None if inputs.held is None else inputs.held.command
        if self._split_policy is not None:
            policy_input = self._split_policy.preprocess(frame.image_rgb)
            t_pre_ns = time.perf_counter_ns()
            action = self._split_policy.act_preprocessed(policy_input, instruction)
        else:
            t_pre_ns = t_start_ns
            action = self.policy.act(frame.image_rgb, instruction)
        t_policy_ns = time.perf_counter_ns()
        mode = Mode.ADVISED if instruction is not None else Mode.FALLBACK
        ahead = decision_ahead(action, self.settings.decision_threshold)
        # A drive's first tick counts as a decision seen, for a policy with a class head; one
        # without (teleop, fakes) never sees a decision, so never waits.
        fresh = self._ahead_ns is None and class_probs(action) is not None
        if ahead or fresh:
            self._ahead_ns = inputs.now_ns
        # Waiting is for advice that can come: a car without an advisor drives on its own head.
        waiting = (
            (ahead or self._wait_outlasts(inputs.now_ns, fresh))
            and mode is Mode.FALLBACK
            and self.link is not None
            and self._advise_ns > 0
        )
        steering, throttle, command = action.steering, action.throttle, action.command
        if waiting:
            # The car keeps to its lane (V's MIDDLE row) rather than commit to the side its
            # own class head guesses: the advice may say the other.
            steering, throttle, command = value_row(action, Command.MIDDLE)
        elif instruction is Command.MIDDLE and ahead and self.settings.middle_ahead == "keep-side":
            # A MIDDLE while the policy still sees the obstacle does not undo the side chosen
            # for it: a VLM misreads a scene in runs, and straight on is into the obstacle.
            side = self.cache.side(inputs.odometer_m)
            if side is not None:
                steering, throttle, command = value_row(action, side.command)
        steering, throttle = apply_limits(
            steering,
            throttle,
            mode=mode,
            settings=self.settings,
            age_s=inputs.instruction_age_s,
            waiting=waiting,
        )
        if waiting:
            throttle = min(throttle, self._waiting_throttle(inputs.odometer_m))
        else:
            self._waiting_from_m = None
        decision = Decision(
            mode, steering, throttle, command, decision_ahead=ahead, waiting=waiting
        )
        return decision, TickTimes(t_pre_ns - t_start_ns, t_policy_ns - t_pre_ns, 0)

    def _wait_outlasts(self, now_ns: int, fresh: bool) -> bool:
        """With `--wait-ends advice`, a drive begins as a wait (nothing is known before its
        first answer), and a wait goes on while the class head sees no decision, for up to
        one answer's time since it last saw one: in glare it may miss an obstacle for a second
        or two, and full throttle then spends the room the wait kept."""
        return (
            self.settings.wait_ends == "advice"
            and (fresh or self._waiting_from_m is not None)
            and self._ahead_ns is not None
            and now_ns - self._ahead_ns < self._answer_time_ns()
        )

    def _waiting_throttle(self, odometer_m: float) -> float:
        """The most throttle while waiting for advice: slow enough that a frame taken now is
        still within the reach when its answer comes, and the decision not too near (slower
        the slower the advisor); none once the car is the reach past where it began to wait,
        or past the frame of the newest answer since, so an advisor that never answers
        leaves the car standing short of the decision rather than creeping into it."""
        reach_m = min(self.settings.advice_reach_m, self.settings.wait_reach_m)
        start_m = odometer_m if self._waiting_from_m is None else self._waiting_from_m
        if self.cache.answered_odometer_m is not None:
            start_m = max(start_m, self.cache.answered_odometer_m)
        self._waiting_from_m = start_m
        if odometer_m >= start_m + reach_m:
            return 0.0
        speed_mps = reach_m / max(1e-9, self._answer_time_ns() / 1e9)
        return min(1.0, speed_mps / self.settings.full_throttle_speed_mps)

    def _answer_time_ns(self) -> float:
        """How long an answer takes, as measured; until an answer says, the longest it may
        take (max age): the car does not drive or send as if its advisor were quick before it
        knows."""
        latency_ns = self.cache.answer_latency_ns
        return self.cache.max_age_ns if latency_ns is None else latency_ns

    # -- write --------------------------------------------------------------------------------
    def publish(self, inputs: Inputs, decision: Decision) -> Telemetry | None:
        """Returns the telemetry message sent this tick, if one was."""
        self.actuator.apply(decision.steering, decision.throttle)
        self.odometer.on_command(decision.throttle, inputs.now_ns)
        self._log_mode(decision)
        frame = inputs.frame
        if self.link is None:
            return None
        asking = decision.decision_ahead or decision.waiting
        if frame is not None and self._advise_due(inputs.now_ns, frame, asking):
            self._offer_frame(inputs, frame)
        if inputs.now_ns < self._next_telemetry_ns:
            return None
        self._next_telemetry_ns = inputs.now_ns + self._telemetry_ns - self._tick_ns // 2
        telemetry = self._telemetry(inputs, decision)
        self.link.offer_telemetry(telemetry)
        return telemetry

    def _advise_due(self, now_ns: int, frame: CameraFrame, ahead: bool) -> bool:
        """A frame may go now: where no decision is ahead the advisor is asked seldom, since
        nothing there needs it; where one is, the frames in flight are spread over the time an
        answer takes, so answers keep coming instead of in bursts; until an answer says how long
        that is, over max age, the longest it may be, rather than as for a quick advisor (both
        periods half a tick early, so a period that is a whole number of ticks is kept)."""
        period_ns = self._idle_advise_ns
        if ahead:
            period_ns = max(self._advise_ns, round(self._answer_time_ns() / self.settings.inflight))
        return (
            self._advise_ns > 0
            and (
                self._last_advised_ns is None
                or now_ns >= self._last_advised_ns + period_ns - self._tick_ns // 2
            )
            and frame.index != self._last_sent_index
            and self.cache.unanswered() < self.settings.inflight
        )

    def _offer_frame(self, inputs: Inputs, frame: CameraFrame) -> None:
        assert self.link is not None
        job = FrameJob(
            self._seq + 1, frame.t_capture_ns, frame.image_rgb, frame.meta, self._camera_geometry
        )
        if not self.link.offer_frame(job):
            self.publisher_busy += 1  # the previous frame is still being encoded or sent
            return
        self._seq += 1
        self.cache.note_sent(job.seq, job.t_capture_ns, inputs.odometer_m)
        self._last_sent_index = frame.index
        self._last_advised_ns = inputs.now_ns
        self.frames_offered += 1

    def _telemetry(self, inputs: Inputs, decision: Decision) -> Telemetry:
        return Telemetry(
            vehicle=self.vehicle,
            t_ns=inputs.now_ns,
            mode=decision.mode,
            steering=decision.steering,
            throttle=decision.throttle,
            command=decision.command,
            instruction_age_s=inputs.instruction_age_s,
            loop_hz=self.rate.hz,
        )

    def _log_mode(self, decision: Decision) -> None:
        if decision.mode is not self.mode:
            why = f" ({', '.join(decision.stop_reasons)})" if decision.stop_reasons else ""
            log.info("mode %s -> %s%s", self.mode or "start", decision.mode, why)
            self.mode = decision.mode

    # -- one tick, and the paced loop ---------------------------------------------------------
    def tick(self) -> TickReport:
        """One read-compute-write; returns at once (an evaluation calls this directly)."""
        t_start_ns = time.perf_counter_ns()
        inputs = self.update()
        decision, times = self.step(inputs)
        if self.watchdog.stopped and decision.mode is not Mode.STOPPED:
            # A stop latched while the tick computed (the hang guard's) wins over its result.
            decision = Decision(Mode.STOPPED, 0.0, 0.0, None, self.watchdog.reasons)
        telemetry = self.publish(inputs, decision)
        self.rate.tick(inputs.now_ns)
        self.ticks += 1
        self.ticks_by_mode[decision.mode] += 1
        frame = inputs.frame
        new_frame = None
        if frame is not None and frame.index != self._last_reported_index:
            self._last_reported_index = frame.index
            new_frame = frame
        total_ns = time.perf_counter_ns() - t_start_ns
        report = TickReport(
            inputs.now_ns,
            decision,
            inputs.instruction_age_s,
            TickTimes(times.preprocess_ns, times.policy_ns, total_ns),
            frame=new_frame,
            held=inputs.held,
            odometer_m=inputs.odometer_m,
            answers=inputs.answers,
            telemetry=telemetry,
        )
        self.last = report
        return report

    def run(
        self,
        stop: threading.Event,
        *,
        max_ticks: int | None = None,
        until: Callable[[], bool] | None = None,
        on_tick: Callable[[TickReport], None] | None = None,
    ) -> int:
        """Tick at the settings' rate on the wall clock until `stop` is set, `max_ticks` ticks
        ran, or `until()` holds; missed deadlines go to the watchdog, and a tick that runs as
        long as that many deadlines is stopped from outside by a HangGuard. Returns the ticks
        run."""
        limit = self.watchdog.max_missed_deadlines
        if limit == 0:
            return self._run(stop, max_ticks, until, on_tick, None)
        with HangGuard(self.watchdog, self.actuator.halt, limit * self._tick_ns / 1e9) as guard:
            return self._run(stop, max_ticks, until, on_tick, guard)

    def _run(
        self,
        stop: threading.Event,
        max_ticks: int | None,
        until: Callable[[], bool] | None,
        on_tick: Callable[[TickReport], None] | None,
        guard: HangGuard | None,
    ) -> int:
        keeper = RateKeeper(self.settings.rate_hz)
        ran = 0
        last_lag_log_s = 0.0
        while not stop.is_set() and (max_ticks is None or ran < max_ticks):
            report = self.tick()
            if guard is not None:
                guard.tick_finished()
            ran += 1
            if on_tick is not None:
                on_tick(report)
            if until is not None and until():
                break
            missed = keeper.keep_time()
            self.watchdog.note_deadline(missed)
            self.deadlines_missed += missed
            if missed and time.monotonic() - last_lag_log_s >= 1.0:
                last_lag_log_s = time.monotonic()
                log.log(
                    # Where late ticks stop nothing (a simulator waits for them), a caller
                    # sums them up at the end (deadlines_missed) rather than warn each second.
                    logging.WARNING if guard is not None else logging.DEBUG,
                    "loop lagging: %.1f ms late (%d deadlines missed of %d ticks)",
                    keeper.last_lag_s * 1e3,
                    keeper.missed_deadlines,
                    keeper.frames,
                )
        return ran
