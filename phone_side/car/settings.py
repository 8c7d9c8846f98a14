"""How the car drives, declared once: `drive`, `record`, `demo`, `eval`, the evaluation suites
and the trial settings are all built from `DriveSettings` (its table is in docs/car.md)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from shared import setting

# What an advisor's MIDDLE does while the policy sees a decision ahead (docs/car.md).
MiddleAhead = Literal["keep-side", "follow"]
# Whether the car drives on the next decision an answer names (docs/car.md).
NextDecision = Literal["wait", "use"]
# Which answer's command the car drives on: the newest one's, or the one its answers agree on.
FirstCommand = Literal["vote", "newest"]
# What ends a wait for advice: usable advice only, or also the class head seeing no decision.
WaitEnds = Literal["advice", "clear"]
# How the policy uses the mirror image of what it sees (docs/car.md, "The mirror image").
Mirror = Literal["average", "decision", "off"]

# Late ticks in a row that stop a real car. A simulator's world advances one tick per command,
# so a late tick harms nothing there and the stop is off.
DEADLINES_ON_A_CAR = 5


@dataclass(frozen=True, slots=True)
class DriveSettings:
    """Validated once, when built; every field is a declared setting."""

    policy: str | None = setting(
        None, "policy file: a checkpoint (.pt) or an ONNX export (.onnx)", metavar="PATH",
        none="the shipped default",
    )  # fmt: skip
    # The loop shares the cores with the camera, the frame encoder and the simulator; on a
    # loaded 2-core box 2 threads were 10x slower at p50 than 1.
    threads: int = setting(1, "CPU threads for the policy")
    mirror: Mirror = setting(
        "decision", "decision: the policy sees each frame once and averages the decision it "
        "makes from the frame's layout with the one from the layout mirrored (LEFT and RIGHT "
        "swapped, steering negated), so it decides alike either way round (a policy deciding "
        "from the class token runs one pass); average: it judges each frame as it is and as its "
        "mirror image and averages the two the same way, twice the inference; off: one pass",
    )  # fmt: skip
    rate_hz: float = setting(30.0, "control rate", unit="Hz", flag="--rate")
    telemetry_hz: float = setting(5.0, "telemetry rate", unit="Hz")
    advise_hz: float = setting(
        10.0, "most frames a second to the advisor while a decision is ahead; 0: none", unit="Hz"
    )
    idle_advise_hz: float = setting(
        1.0, "most frames a second to the advisor while no decision is ahead", unit="Hz"
    )
    inflight: int = setting(20, "most unanswered frames at once", metavar="K")
    max_age_s: float = setting(12.0, "an instruction older than this is never used", unit="s")
    advice_reach_m: float = setting(
        2.0, "an instruction that does not say how far it holds is used for this far past its "
        "frame", unit="m", flag="--advice-reach",
    )  # fmt: skip
    wait_reach_m: float = setting(
        1.0, "waiting for advice, the car drives no farther than this (nor than --advice-reach) "
        "in one answer's time: the nearer the decision when its answer comes, the less room to "
        "carry it out", unit="m", flag="--wait-reach",
    )  # fmt: skip
    wait_ends: WaitEnds = setting(
        "advice", "what ends a wait for advice besides usable advice: clear, the class head "
        "seeing no decision ahead; advice, its seeing none for one answer's time, and a drive "
        "begins as a wait (in glare the class head may miss an obstacle for seconds)",
    )  # fmt: skip
    decision_threshold: float = setting(
        0.5, "a decision is ahead when the policy's class head gives LEFT + RIGHT this much",
        metavar="P",
    )  # fmt: skip
    middle_ahead: MiddleAhead = setting(
        "keep-side", "an advisor's MIDDLE while the policy sees a decision ahead: keep-side "
        "drives on the newest LEFT / RIGHT still held (a misread obstacle), follow obeys it",
    )  # fmt: skip
    next_decision: NextDecision = setting(
        "use", "an answer's next decision (then_command): use drives on it once past the first, "
        "as far as the answers agree on it (--next-agreement), instead of waiting a latency at "
        "each decision; wait asks a fresh answer for each",
    )  # fmt: skip
    next_agreement: float = setting(
        0.5, "with --next-decision use: the share of the answers holding a command where the car "
        "is that must name the next decision's (the most named) before the car drives on it, "
        "else it waits as for no advice; 0: the newest answer alone", metavar="F",
    )  # fmt: skip
    first_command: FirstCommand = setting(
        "vote", "the command in use: vote takes the one the answers holding a command where the "
        "car is agree on (as --next-agreement judges a next decision), since a VLM misreads in "
        "runs; newest takes the newest answer's",
    )  # fmt: skip
    wait_throttle_scale: float = setting(
        0.25, "throttle factor while a decision is ahead and no usable instruction is held",
        metavar="F",
    )  # fmt: skip
    jpeg_quality: int = setting(80, "JPEG quality of the frames to the advisor", metavar="Q")
    fallback_throttle_scale: float = setting(
        1.0, "throttle factor while no decision is ahead and no usable instruction is held",
        metavar="F",
    )  # fmt: skip
    full_throttle_speed_mps: float = setting(
        1.0, "dead reckoning: the car's speed at full throttle, where the platform has no "
        "odometer (calibrate it on the high side)", unit="m/s", flag="--full-throttle-speed",
    )  # fmt: skip
    max_throttle: float = setting(1.0, "throttle cap", metavar="T")
    full_speed_age_s: float | None = setting(
        None, "advised by an instruction older than this, throttle x this / age", unit="s",
        none="off",
    )  # fmt: skip
    camera_height_m: float = setting(
        0.18, "the camera's height above the floor, sent to the advisor", unit="m",
        flag="--camera-height",
    )  # fmt: skip
    camera_pitch_deg: float = setting(
        -6.0, "the camera's pitch (negative looks down), sent to the advisor", unit="deg",
        flag="--camera-pitch",
    )  # fmt: skip
    camera_stall_s: float = setting(
        0.5, "stop when the newest camera frame is older than this", unit="s"
    )
    max_missed_deadlines: int | None = setting(
        None, "stop after this many late ticks in a row; 0: never", metavar="N",
        none=f"{DEADLINES_ON_A_CAR} on a car, 0 on a simulator",
    )  # fmt: skip

    def __post_init__(self) -> None:
        if self.threads < 1:
            raise ValueError("--threads must be >= 1")
        if self.rate_hz <= 0 or self.telemetry_hz <= 0:
            raise ValueError("--rate and --telemetry-hz must be > 0")
        if self.advise_hz < 0:
            raise ValueError("--advise-hz must be >= 0")
        if not self.idle_advise_hz > 0:
            raise ValueError("--idle-advise-hz must be > 0")
        if not all(
            m > 0 for m in (self.advice_reach_m, self.wait_reach_m, self.full_throttle_speed_mps)
        ):
            raise ValueError("--advice-reach, --wait-reach and --full-throttle-speed must be > 0")
        if not 0.0 < self.decision_threshold <= 1.0:
            raise ValueError("--decision-threshold must be in (0, 1]")
        if not 0.0 <= self.next_agreement <= 1.0:
            raise ValueError("--next-agreement must be in [0, 1]")
        if not 0.0 <= self.wait_throttle_scale <= 1.0:
            raise ValueError("--wait-throttle-scale must be in [0, 1]")
        if self.inflight < 1:
            raise ValueError("--inflight must be >= 1")
        if not 0.02 <= self.camera_height_m <= 3.0 or not -60 <= self.camera_pitch_deg <= 30:
            raise ValueError("--camera-height must be in [0.02, 3] m, --camera-pitch in [-60, 30]")
        if self.max_age_s <= 0:
            raise ValueError("--max-age must be > 0 s")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"--jpeg-quality must be in 1..100, got {self.jpeg_quality}")
        if not 0.0 <= self.fallback_throttle_scale <= 1.0:
            raise ValueError("--fallback-throttle-scale must be in [0, 1]")
        if self.full_speed_age_s is not None and not self.full_speed_age_s > 0:
            raise ValueError("--full-speed-age must be > 0 s")
        if not 0.0 <= self.max_throttle <= 1.0:
            raise ValueError("--max-throttle must be in [0, 1]")
        if self.camera_stall_s <= 0:
            raise ValueError("--camera-stall must be > 0 s")
        if self.max_missed_deadlines is not None and self.max_missed_deadlines < 0:
            raise ValueError("--max-missed-deadlines must be >= 0")

    def missed_deadlines_limit(self, *, stepped: bool) -> int:
        """The late ticks in a row that stop the car on this platform; 0: never."""
        if self.max_missed_deadlines is not None:
            return self.max_missed_deadlines
        return 0 if stepped else DEADLINES_ON_A_CAR
