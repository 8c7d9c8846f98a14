"""`codriver-car import-openbot`: convert an OpenBot phone recording into our route dataset.

An OpenBot session folder holds
    sensor_data/rgbFrames.txt     timestamp[ns],frame
    sensor_data/ctrlLog.txt       timestamp[ns],leftCtrl,rightCtrl   (event based, -255..255)
    sensor_data/indicatorLog.txt  timestamp[ns],signal               (event based, -1/0/1)
    images/<frame>_crop.jpeg

Controls and indicator are events, not per frame, so each frame takes the last event at or
before its timestamp (as OpenBot's own associate_frames.py does). Mapping (docs/policy.md):
    indicator -1 / 0 / 1  -> LEFT / MIDDLE / RIGHT; before the first event, or with an empty
                             indicator log, 0 (MIDDLE), OpenBot's own default
    l, r = leftCtrl / ctrl_scale, rightCtrl / ctrl_scale        (ctrl_scale 255 by default)
    throttle = clip((l + r) / 2, 0, 1)    steering = clip((l - r) / 2, -1, 1)  (> 0 turns right)
The session is cut into one route per run of equal indicator, since a route has one label.
Frames before the first control, stationary frames (l = r = 0) and reverse throttle are
dropped or clipped and counted in the report, never silently.
"""

from __future__ import annotations

import argparse
import bisect
import logging
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from phone_side.car.camera_profiles import get_profile
from phone_side.car.dataset import DatasetError, RouteWriter, read_image_rgb
from shared import Command

log = logging.getLogger(__name__)

INDICATOR_TO_COMMAND = {-1: Command.LEFT, 0: Command.MIDDLE, 1: Command.RIGHT}


@dataclass
class ImportReport:
    routes: list[str] = field(default_factory=list)
    frames_written: int = 0
    frames_in_log: int = 0
    dropped_before_first_control: int = 0
    dropped_stationary: int = 0
    clipped_reverse: int = 0
    empty_indicator_log: bool = False


def read_log(path: Path, columns: int) -> list[tuple[int, ...]]:
    """Rows of `columns` integers after the header line; commas or whitespace separate values.

    An empty file (or a header only) gives []. A missing file or a bad row raises DatasetError.
    """
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        raise DatasetError(f"missing {path}") from None
    rows = []
    for line_no, line in enumerate(lines[1:], start=2):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        values = [v for v in re.split(r"[,\s]+", line.strip()) if v]
        try:
            if len(values) < columns:
                raise ValueError
            rows.append(tuple(int(float(v)) for v in values[:columns]))
        except ValueError:
            msg = f"{path} line {line_no}: expected {columns} numbers, got {line!r}"
            raise DatasetError(msg) from None
    return sorted(rows)


def wheels_to_action(left: int, right: int, ctrl_scale: float) -> tuple[float, float]:
    """OpenBot wheel commands -> (steering, throttle) before clipping; see the module docstring."""
    left_n, right_n = left / ctrl_scale, right / ctrl_scale
    return (left_n - right_n) / 2.0, (left_n + right_n) / 2.0


def _last_at_or_before(times: list[int], t: int) -> int:
    """Index of the last event with time <= t, or -1 if none."""
    return bisect.bisect_right(times, t) - 1


def import_openbot(
    session_dir: str | Path,
    out_root: str | Path,
    *,
    label: Command | None = None,
    route_prefix: str | None = None,
    ctrl_scale: float = 255.0,
    keep_stationary: bool = False,
    camera_profile: str = "resize",
) -> ImportReport:
    """Convert one OpenBot session folder into routes under out_root; returns what was done.

    `label` forces one label for the whole session (one route) instead of the indicator's.
    """
    get_profile(camera_profile)
    session = Path(session_dir)
    sensor = session / "sensor_data"
    prefix = route_prefix or re.sub(r"[^A-Za-z0-9_.-]", "_", session.resolve().name)
    frames = read_log(sensor / "rgbFrames.txt", 2)  # (t_ns, frame)
    controls = read_log(sensor / "ctrlLog.txt", 3)  # (t_ns, left, right)
    indicator = read_log(sensor / "indicatorLog.txt", 2)  # (t_ns, signal)
    if not frames:
        raise DatasetError(f"{sensor / 'rgbFrames.txt'} lists no frames")
    if not controls:
        raise DatasetError(f"{sensor / 'ctrlLog.txt'} holds no control events")
    for t_ns, signal in indicator:
        if signal not in INDICATOR_TO_COMMAND:
            raise DatasetError(f"{sensor / 'indicatorLog.txt'}: signal {signal} at {t_ns} ns")
    report = ImportReport(frames_in_log=len(frames), empty_indicator_log=not indicator)
    if not indicator and label is None:
        log.warning(
            "%s is empty: all frames are MIDDLE (OpenBot's default)", sensor / "indicatorLog.txt"
        )

    ctrl_t = [c[0] for c in controls]
    ind_t = [i[0] for i in indicator]
    samples: list[tuple[Command, int, int, float, float]] = []  # (label, t_ns, frame, s, t)
    for t_ns, frame in frames:
        c = _last_at_or_before(ctrl_t, t_ns)
        if c < 0:
            report.dropped_before_first_control += 1
            continue
        _, left, right = controls[c]
        if left == 0 and right == 0 and not keep_stationary:
            report.dropped_stationary += 1
            continue
        steering, throttle = wheels_to_action(left, right, ctrl_scale)
        if throttle < 0:
            report.clipped_reverse += 1
        i = _last_at_or_before(ind_t, t_ns)
        if label is not None:
            command = label
        else:
            command = INDICATOR_TO_COMMAND[indicator[i][1] if i >= 0 else 0]
        samples.append(
            (command, t_ns, frame, min(1.0, max(-1.0, steering)), min(1.0, max(0.0, throttle)))
        )

    segments: list[list[tuple[Command, int, int, float, float]]] = []
    for s in samples:
        if not segments or segments[-1][-1][0] is not s[0]:
            segments.append([])
        segments[-1].append(s)
    for k, segment in enumerate(segments):
        route_id = f"{prefix}-{k:03d}"
        extra: dict[str, Any] = {"openbot_session": str(session), "segment": k}
        with RouteWriter(
            out_root,
            route_id,
            label=segment[0][0],
            source="openbot",
            camera_profile=camera_profile,
            extra=extra,
        ) as w:
            for _, t_ns, frame, steering, throttle in segment:
                image = read_image_rgb(session / "images" / f"{frame}_crop.jpeg")
                w.add(image, t_ns, steering, throttle)
        report.routes.append(route_id)
        report.frames_written += len(segment)
    return report


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "import-openbot",
        help="convert OpenBot phone recordings into the route dataset",
        description="Convert OpenBot session folders (sensor_data/, images/) into routes under "
        "--out (docs/dataset.md). The indicator gives the label (-1/0/1 -> LEFT/MIDDLE/RIGHT); "
        "one route per run of equal indicator.",
    )
    p.add_argument("sessions", nargs="+", help="OpenBot session folders")
    p.add_argument("--out", required=True, help="dataset folder to write routes into")
    p.add_argument("--label", choices=[c.value for c in Command], help="force one label")
    p.add_argument("--ctrl-scale", type=float, default=255.0, help="wheel command full scale")
    p.add_argument("--keep-stationary", action="store_true", help="keep frames with l = r = 0")
    p.add_argument("--camera-profile", default="resize", help="profile recorded in the routes")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    for session in args.sessions:
        try:
            report = import_openbot(
                session,
                args.out,
                label=Command(args.label) if args.label else None,
                ctrl_scale=args.ctrl_scale,
                keep_stationary=args.keep_stationary,
                camera_profile=args.camera_profile,
            )
        except (DatasetError, FileExistsError) as e:
            print(f"error: {e}")
            return 2
        print(f"{session}: {report}")
    return 0
