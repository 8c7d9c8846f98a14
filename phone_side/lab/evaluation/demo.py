"""`codriver-car demo`: the whole system on one machine, in real time.

Starts `codriver-server` (the embedded weight-free `vision` advisor) as a separate process,
drives the simulated car through a scenario over zenoh with the shipped policy, prints the
dashboard URL, and at the end prints the outcome and writes an animated GIF of the camera view
with the instruction overlaid and a top-down plot of the path. `--rerun` also shows the drive
live in the Rerun viewer (or saves it as an .rrd file), the scenario's map under the path.
"""

from __future__ import annotations

import argparse
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from phone_side.car.rerun_view import add_rerun_arg, is_url, rerun_view
from phone_side.car.settings import DriveSettings
from shared import CodriverError, Command, Mode, add_setting_args, given_settings

if TYPE_CHECKING:
    from PIL import Image

    from phone_side.car.control_loop import TickReport
    from phone_side.car.policy.inference import DrivingPolicy
    from phone_side.car.policy.onnx_inference import OnnxPolicy
    from phone_side.car.rerun_view import RerunView
    from phone_side.lab.sim.hallway_sim import HallwaySim, Outcome
    from phone_side.lab.sim.scenario import Scenario

GIF_EVERY_N_TICKS = 3  # 10 frames/s at the 30 Hz loop rate
GIF_MAX_BYTES = 1_000_000
# (keep every n-th frame, scale) tried in turn until the GIF fits GIF_MAX_BYTES
GIF_FITS = ((1, 1.0), (2, 1.0), (2, 0.75), (3, 0.75), (4, 0.5), (8, 0.5))
PROGRESS_EVERY_S = 2.0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "demo", help="the simulated closed loop with the embedded advisor, in real time",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    add = parser.add_argument
    add("--scenario", default="zigzag", help="built-in scenario or JSON file (zigzag)")
    add("--seed", type=int, default=0, help="scenario seed (0)")
    add("--backend", choices=("vision", "oracle"), default="vision", help="advisor (vision)")
    add("--out", type=Path, default=Path("runs/demo"), help="where the GIF and plot go")
    add("--http-port", type=int, default=0, help="dashboard port (0: a free one)")
    add("--max-seconds", type=float, help="stop after this many seconds (the scenario's timeout)")
    add_rerun_arg(parser)
    add_setting_args(parser.add_argument_group("car"), DriveSettings)
    parser.set_defaults(func=run)


@dataclass
class Recording:
    """What the demo keeps of each tick: overlaid frames for the GIF, poses for the map."""

    frames: list[np.ndarray] = field(default_factory=list)
    path: list[tuple[float, float, Command]] = field(default_factory=list)
    ages_s: list[float] = field(default_factory=list)
    ticks: int = 0
    advised: int = 0
    deadlines_missed: int = 0


def run(args: argparse.Namespace) -> int:
    try:
        settings = DriveSettings(**given_settings(DriveSettings, args))
    except ValueError as err:  # an out-of-range flag
        print(f"codriver-car demo: error: {err}")
        return 2
    from phone_side.car.policy.load import load_car_policy
    from phone_side.lab.evaluation.server_process import (
        ServerProcess,
        free_local_endpoint,
        free_local_port,
    )
    from phone_side.lab.sim.scenario import load_scenario

    try:  # before the advisor starts: a typo is one line, and no process is left behind
        scenario = load_scenario(args.scenario)
        policy = load_car_policy(settings)
    except CodriverError as err:
        print(f"codriver-car demo: error: {err}")
        return 2
    endpoint = free_local_endpoint()
    http_port = args.http_port or free_local_port()
    server_args = ["--backend", args.backend, "--listen", endpoint,
                   "--http", f"127.0.0.1:{http_port}", "--server-id", "demo",
                   "--log-level", "WARNING"]  # fmt: skip
    name = f"demo {scenario.name} seed {args.seed}"
    try:  # the view first: without rerun-sdk, one line and no advisor started
        with (
            rerun_view(args.rerun, name=name) as view,
            ServerProcess(server_args) as server,
        ):
            print(f"advisor: codriver-server pid {server.pid}, backend {args.backend}")
            print(f"dashboard: http://127.0.0.1:{http_port}/")
            recording, outcome = _drive(args, settings, scenario, policy, endpoint, view)
    except KeyboardInterrupt:
        print("demo interrupted; the advisor process was stopped")
        return 130
    except (CodriverError, TimeoutError, OSError) as err:
        print(f"codriver-car demo: error: {err}")
        return 2
    _report(args, settings, recording, outcome)
    return 0 if outcome is not None and outcome.kind == "success" else 1


def _drive(
    args: argparse.Namespace,
    settings: DriveSettings,
    scenario: Scenario,
    policy: DrivingPolicy | OnnxPolicy,
    endpoint: str,
    view: RerunView | None = None,
) -> tuple[Recording, Outcome | None]:
    from phone_side.car.advisor_link import ZenohLink
    from phone_side.car.control_loop import ControlLoop
    from phone_side.lab.evaluation.trial import wait_for
    from phone_side.lab.sim.camera import rig_for_profile
    from phone_side.lab.sim.hallway_sim import HallwaySim
    from phone_side.lab.sim.map_lines import rerun_map
    from phone_side.lab.sim.platform import SimPlatform
    from shared import MonotonicClock, SessionConfig, open_session

    clock = MonotonicClock()
    session_config = SessionConfig(mode="peer", listen=("tcp/127.0.0.1:0",), connect=(endpoint,))
    rig = rig_for_profile(policy.profile.name)
    sim = HallwaySim(scenario, seed=args.seed, control_hz=settings.rate_hz, camera=rig)
    with (
        SimPlatform(sim, clock) as platform,  # closes the simulator
        open_session(session_config) as session,
        ZenohLink(session, "demo-car", jpeg_quality=settings.jpeg_quality) as link,
    ):
        wait_for(lambda: link.advisor_present, 15.0, "the advisor never subscribed")
        loop = ControlLoop(
            settings, vehicle="demo-car",
            camera=platform.camera, actuator=platform.actuator, policy=policy,
            clock=clock, link=link, odometer=platform.odometer, stepped=True,
        )  # fmt: skip
        platform.reset(args.seed)
        if view is not None:
            view.log_map(*rerun_map(scenario))
        recording = Recording()

        def on_tick(report: TickReport) -> None:
            recording.ticks += 1
            x_m, y_m, _ = sim.pose
            command = report.decision.command or Command.MIDDLE
            recording.path.append((x_m, y_m, command))
            if report.decision.mode is Mode.ADVISED:
                recording.advised += 1
                if report.instruction_age_s is not None:
                    recording.ages_s.append(report.instruction_age_s)
            frame = platform.camera.latest()
            if frame is not None and recording.ticks % GIF_EVERY_N_TICKS == 1:
                recording.frames.append(_overlay(frame.image_rgb, report))

        max_s = args.max_seconds or scenario.timeout_s + 1.0
        print(f"driving {scenario.name} in real time at {settings.rate_hz:g} Hz (Ctrl-C stops)")
        progress = Progress(scenario.goal_x_m, sim)

        def on_tick_with_progress(report: TickReport) -> None:
            on_tick(report)
            progress(report, recording)
            if view is not None:
                view(report)

        loop.run(
            threading.Event(),
            max_ticks=int(max_s * settings.rate_hz),
            until=lambda: platform.done,
            on_tick=on_tick_with_progress,
        )
        recording.deadlines_missed = loop.deadlines_missed
        return recording, platform.outcome


class Progress:
    """One line every PROGRESS_EVERY_S of driving: time, distance to the goal, what drives."""

    def __init__(self, goal_x_m: float, sim: HallwaySim) -> None:
        self.goal_x_m = goal_x_m
        self.sim = sim
        self._next_s = PROGRESS_EVERY_S

    def __call__(self, report: TickReport, recording: Recording) -> None:
        t_s = self.sim.t_s
        if t_s < self._next_s:
            return
        self._next_s += PROGRESS_EVERY_S
        decision, age = report.decision, report.instruction_age_s
        command = f" {decision.command.value}" if decision.command is not None else ""
        held = f" ({age:.2f} s old)" if age is not None else ""
        print(
            f"  {t_s:5.1f} s  x {self.sim.pose[0]:5.1f} of {self.goal_x_m:.1f} m  "
            f"{decision.mode.value}{command}{held}; "
            f"{recording.advised / recording.ticks:.0%} of ticks advised so far",
            flush=True,
        )


def _overlay(image_rgb: np.ndarray, report: TickReport) -> np.ndarray:
    """The frame with a bar on top: mode, command in use, and its age."""
    import cv2

    decision, age = report.decision, report.instruction_age_s
    text = decision.mode.value.upper()
    if decision.command is not None:
        text += f" {decision.command.value}"
    if age is not None:
        text += f" {age:.1f}s"
    canvas = image_rgb.copy()
    colour = (40, 200, 40) if decision.mode is Mode.ADVISED else (230, 160, 20)
    cv2.rectangle(canvas, (0, 0), (canvas.shape[1], 18), (0, 0, 0), -1)
    cv2.putText(canvas, text, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA)
    return canvas


def _report(
    args: argparse.Namespace,
    settings: DriveSettings,
    recording: Recording,
    outcome: Outcome | None,
) -> None:
    kind = "timeout" if outcome is None else outcome.kind
    detail = outcome.detail if outcome is not None and outcome.kind == "collision" else ""
    t_s = recording.ticks / settings.rate_hz if outcome is None else outcome.t_s
    advised = recording.advised / recording.ticks if recording.ticks else 0.0
    print(f"outcome: {kind}{f' ({detail})' if detail else ''} after {t_s:.1f} s")
    print(f"advised {advised:.0%} of {recording.ticks} ticks", end="")
    if recording.ages_s:
        ages = np.asarray(recording.ages_s)
        print(f"; instruction age p50 {np.percentile(ages, 50):.2f} s, "
              f"p90 {np.percentile(ages, 90):.2f} s, max {ages.max():.2f} s")  # fmt: skip
    else:
        print()
    if recording.deadlines_missed:
        print(
            f"{recording.deadlines_missed} of {recording.ticks} ticks ran past their "
            f"{1e3 / settings.rate_hz:.0f} ms period on this machine; the simulated car waited "
            "for them (on a car, missed deadlines in a row stop it)"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    gif = args.out / f"{args.scenario}-camera.gif"
    if recording.frames:
        size = write_gif(gif, recording.frames, 1000 * GIF_EVERY_N_TICKS / settings.rate_hz)
        print(f"camera view with instructions: {gif} ({size / 1e6:.2f} MB)")
    plot = args.out / f"{args.scenario}-path.png"
    _plot_path(plot, args, recording, f"{kind} after {t_s:.1f} s, advised {advised:.0%}")
    print(f"top-down path: {plot}")
    if args.rerun is not None:
        print(f"rerun: {_rerun_where(args.rerun)}")


def _rerun_where(target: str) -> str:
    if target == "spawn" or is_url(target):
        return f"streamed to the viewer{'' if target == 'spawn' else f' at {target}'}"
    path = Path(target)
    size = f" ({path.stat().st_size / 1e6:.1f} MB)" if path.exists() else ""
    return f"recording {path}{size}; open it with `rerun {path}`"


def write_gif(path: Path, frames: list[np.ndarray], frame_ms: float) -> int:
    """An animated GIF of `frames` in real time, under GIF_MAX_BYTES where GIF_FITS allows
    (fewer frames, then smaller ones); returns its size in bytes."""
    from PIL import Image

    quantized: dict[float, list[Image.Image]] = {}  # per scale, each frame once
    for every, scale in GIF_FITS:
        if scale not in quantized:
            quantized[scale] = [_gif_frame(Image.fromarray(frame), scale) for frame in frames]
        images = quantized[scale][::every]
        images[0].save(
            path, save_all=True, append_images=images[1:], duration=round(frame_ms * every),
            loop=0, optimize=True,
        )  # fmt: skip
        if path.stat().st_size <= GIF_MAX_BYTES:
            break
    return path.stat().st_size


def _gif_frame(image: Image.Image, scale: float) -> Image.Image:
    """Scaled, then 64 colours without dithering: renders keep their look and compress well."""
    from PIL import Image

    if scale != 1.0:
        size = (round(image.width * scale), round(image.height * scale))
        image = image.resize(size, Image.Resampling.LANCZOS)
    return image.quantize(64, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)


def _plot_path(path: Path, args: argparse.Namespace, recording: Recording, result: str) -> None:
    import matplotlib.pyplot as plt

    from phone_side.lab.sim.hallway_sim import HallwaySim
    from phone_side.lab.sim.scenario import load_scenario
    from phone_side.lab.sim.snapshot import draw_map

    scenario = load_scenario(args.scenario)
    with HallwaySim(scenario, seed=args.seed, width=32, height=16) as sim:
        sim.reset()
        groups = sim.groups
    x_m, y_m, _ = recording.path[-1] if recording.path else (0.0, 0.0, Command.MIDDLE)
    figure, axes = plt.subplots(figsize=(11, 4))
    draw_map(axes, scenario, groups, recording.path, (x_m, y_m, 0.0))
    axes.set_title(
        f"{scenario.name}: the car's path, coloured by the command it drove with; {result}"
    )
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
