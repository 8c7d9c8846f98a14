"""A live view of a drive in the Rerun viewer, or a recording of it in an .rrd file (`--rerun`).

`RerunView` is a tick hook (`ControlLoop.run(stop, on_tick=view)`, or an evaluation's
`Driver.run(seed, on_tick=view)`). It shows, on one timeline (`drive`: seconds of the car's
clock since the first tick; the wall clock in `drive` and `demo`, simulation time in `eval`):

- the camera (each new frame, JPEG-encoded), framed in the mode's colour and captioned with the
  mode and the instruction in use;
- steering, throttle, the instruction's age and the odometer as time series;
- every advisor answer the car accepted, with its reasoning, and each change of mode, as text;
- the path from above, from the frame's pose where the platform gives one (the simulator's
  ground truth); a real car's frames carry no pose, so there it shows no path.

The hook only puts the tick's report on a queue (a few microseconds); a thread of its own
wakes every `batch_s`, encodes the new frames and sends the batch in columns, so the tick never
waits on rerun. When that thread falls behind, the hook drops whole ticks (counted in
`dropped`) rather than wait, unless `block` (an evaluation in simulation time, where a tick may
wait and a recording should be whole).

Off by default: nothing here imports rerun until a view is opened, so a car without the
`rerun` extra still drives; with `--rerun` and no rerun-sdk, one line says what to install.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import queue
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shared import CodriverError, Command, Mode

if TYPE_CHECKING:
    import rerun as rr

    from phone_side.car.control_loop import TickReport

log = logging.getLogger(__name__)

SPAWN = "spawn"  # `--rerun` alone: start a viewer on this machine and stream to it
URL_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")
VIEWER_PORT = 9876
APPLICATION_ID = "codriver"
TIMELINE = "drive"
INSTALL = "pip install -e '.[rerun]'"

# The entities, also what a test or a script reading an .rrd looks for.
CAMERA = "camera/image"
STATUS = "camera/status"  # a box round the image in the mode's colour, captioned with the status
STEERING = "controls/steering"
THROTTLE = "controls/throttle"
AGE = "advice/age_s"
ANSWERS = "advice/answers"
MODE = "car/mode"
ODOMETER = "car/odometer_m"
PATH = "map/path"  # a segment per new frame with a pose, coloured by the command driven with
SCENE = "map/scene"  # static: what the caller draws with log_map (walls, obstacles, goal)

# A pose this far from the previous one is a new episode (or a teleport), not driving: the
# path breaks there. The car covers a few centimetres a tick.
JUMP_M = 0.5
MAX_BATCH = 64  # ticks sent in one go at most
MIN_WAIT_S = 0.005  # the thread's shortest sleep between batches
CLOSE_TIMEOUT_S = 10.0  # a drive's end waits this long at most for the last batch
COMMAND_RGB = {  # as the demo's map: blue LEFT, grey MIDDLE, red RIGHT
    Command.LEFT: (31, 119, 180),
    Command.MIDDLE: (127, 127, 127),
    Command.RIGHT: (214, 39, 40),
    None: (0, 0, 0),
}
MODE_RGB = {Mode.ADVISED: (40, 200, 40), Mode.FALLBACK: (230, 160, 20), Mode.STOPPED: (220, 40, 40)}
_CLOSE = object()


def require_rerun() -> None:
    """Import rerun; CodriverError naming the extra when rerun-sdk is not installed."""
    try:
        import rerun  # noqa: F401
    except ModuleNotFoundError as err:
        raise CodriverError(
            f"--rerun needs rerun-sdk, which is not installed here: {INSTALL}"
        ) from err


def is_url(target: str) -> bool:
    return target.startswith(URL_SCHEMES)


def viewer_url(port: int = VIEWER_PORT) -> str:
    return f"rerun+http://127.0.0.1:{port}/proxy"


def add_rerun_arg(parser: argparse.ArgumentParser, *, per_trial: bool = False) -> None:
    """`--rerun`: alone, spawn a viewer; `--rerun FILE.rrd`, save to the file; `--rerun URL`
    (rerun+http://HOST:PORT/proxy), stream to a running viewer. `per_trial` (eval): a
    directory instead of a file, one .rrd per trial."""
    where = "DIR" if per_trial else "FILE.rrd"

    def target(value: str) -> str:
        if value == SPAWN or is_url(value):
            return value
        if per_trial and value.endswith(".rrd"):
            raise argparse.ArgumentTypeError(
                f"{value}: eval records each trial apart, so give a directory for the .rrd files"
            )
        if not per_trial and not value.endswith(".rrd"):
            raise argparse.ArgumentTypeError(
                f"{value}: neither an .rrd file to save to nor a rerun+http:// viewer URL"
            )
        return value

    saves = "one .rrd per trial into DIR" if per_trial else "save to FILE.rrd"
    parser.add_argument(
        "--rerun", nargs="?", const=SPAWN, type=target, metavar=f"{where}|URL",
        help=f"show the drive in the Rerun viewer: alone, spawn one; {where}: {saves}; URL "
        f"(rerun+http://HOST:{VIEWER_PORT}/proxy): stream to that viewer (the rerun extra)",
    )  # fmt: skip


@contextlib.contextmanager
def rerun_view(target: str | None, **options: Any) -> Iterator[RerunView | None]:
    """A RerunView to `target` for the block, closed after it; None (and no rerun) for None."""
    if target is None:
        yield None
        return
    with RerunView(target, **options) as view:
        yield view


def spawn_viewer(port: int = VIEWER_PORT) -> str:
    """Start a viewer on this machine (unless one listens on `port`); returns its URL, for
    recordings from other processes (eval's workers) to connect to."""
    require_rerun()
    import rerun as rr

    with _spawning():
        rr.RecordingStream(APPLICATION_ID).spawn(port=port, connect=False)
    return viewer_url(port)


@contextlib.contextmanager
def _spawning() -> Iterator[None]:
    """A viewer that does not start is one line (rerun's own message is a page)."""
    try:
        yield
    except RuntimeError as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise CodriverError(
            f"the Rerun viewer did not start ({first}); save to a file instead: "
            "--rerun FILE.rrd, and open it with `rerun FILE.rrd`"
        ) from err


def status_text(report: TickReport) -> str:
    """The camera's caption: the mode, the command driven with and the advice in use where it
    differs (its age has a plot of its own: a caption that changes seldom is sent seldom)."""
    decision = report.decision
    text = decision.mode.value.upper()
    if decision.command is not None:
        text += f" {decision.command.value}"
    held = report.held
    if held is not None and held.command is not decision.command:
        text += f", advice {held.command.value}"
    if decision.waiting:
        text += ", waiting for advice"
    if decision.stop_reasons:
        text += f" ({', '.join(decision.stop_reasons)})"
    return text


def answer_text(answer: Any) -> str:
    """One advisor answer as a line of the text log."""
    command = "nil" if answer.command is None else answer.command.value
    confidence = "" if answer.confidence is None else f" ({answer.confidence:.2f})"
    reasoning = f": {answer.reasoning}" if answer.reasoning else ""
    return (
        f"{command}{confidence} for frame {answer.frame_seq} from {answer.backend}/"
        f"{answer.model}{reasoning}"
    )


class RerunView:
    """A tick hook that shows the drive in Rerun (see the module's docstring).

    `target`: SPAWN, a rerun+http:// URL, or an .rrd path. `name`: the recording's name in the
    viewer. `jpeg_quality`: frames go as JPEG at this quality (0: raw images, about 20 times
    the bytes and more CPU a frame, bench/rerun_view.py). `max_pending`: ticks queued at most
    before the hook drops (or, with `block`, waits). `batch_s`: how often the thread sends
    what was queued (the view lags by about this plus rerun's own 0.2 s batching; longer
    batches cost less CPU a tick).
    """

    def __init__(
        self,
        target: str = SPAWN,
        *,
        name: str | None = None,
        jpeg_quality: int = 80,
        block: bool = False,
        max_pending: int = 90,
        batch_s: float = 0.2,
    ) -> None:
        require_rerun()
        import rerun as rr

        self.target = target
        self.jpeg_quality = jpeg_quality
        self.block = block
        self.batch_s = batch_s
        self.dropped = 0  # ticks the hook dropped because the thread lagged
        self.failed = False
        self.rec: rr.RecordingStream = rr.RecordingStream(APPLICATION_ID)
        self.rec.set_log_time_enabled(False)  # one timeline: the car's clock
        self.rec.set_log_tick_enabled(False)
        blueprint = _blueprint()
        if target == SPAWN:
            with _spawning():
                self.rec.spawn(port=VIEWER_PORT, default_blueprint=blueprint)
        elif is_url(target):
            self.rec.connect_grpc(target, default_blueprint=blueprint)
        else:
            Path(target).parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(target, default_blueprint=blueprint)
        if name:
            self.rec.send_recording_name(name)
        self._log_styles()
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=max_pending)
        self._t0_ns: int | None = None
        self._mode: Mode | None = None
        self._last_point: tuple[float, float] | None = None
        self._last_place: tuple[Any, Any] | None = None  # (scenario, seed) of the last pose
        self._image_wh: tuple[int, int] | None = None
        self._status: tuple[str, Mode, tuple[int, int]] | None = None  # the caption shown
        self._closed = False
        self._wake = threading.Event()  # close() wakes the thread for the last batch
        self._thread = threading.Thread(target=self._work, name="rerun-view", daemon=True)
        self._thread.start()

    # -- the tick thread ----------------------------------------------------------------------
    def __call__(self, report: TickReport) -> None:
        if self._closed:
            return
        try:
            self._queue.put(report, block=self.block)
        except queue.Full:
            self.dropped += 1

    def log_map(
        self,
        strips: Sequence[Sequence[tuple[float, float]]],
        colors: Sequence[tuple[int, int, int]],
        radii: Sequence[float] | None = None,
    ) -> None:
        """Draw a static map under the path: polylines in the frame of the poses (x ahead, y
        to the left, metres), one colour each (walls, doors, obstacles, the goal line)."""
        import rerun as rr

        flipped = [np.asarray(strip, dtype=np.float32) * (1.0, -1.0) for strip in strips]
        self.rec.log(
            SCENE,
            rr.LineStrips2D(flipped, colors=list(colors), radii=radii, draw_order=10.0),
            static=True,
        )

    def close(self) -> None:
        """Send what is queued, then close the recording (an .rrd is complete after this)."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(queue.Full):  # a sender stuck in rerun: the join times out
            self._queue.put(_CLOSE, timeout=CLOSE_TIMEOUT_S)
        self._wake.set()
        self._thread.join(timeout=CLOSE_TIMEOUT_S)
        if self._thread.is_alive():
            log.warning("rerun view: still sending after %.0f s; closing it", CLOSE_TIMEOUT_S)
        try:
            self.rec.flush(timeout_sec=5.0)
        except Exception as err:  # a viewer gone away: nothing to finish
            log.debug("rerun view: flush failed: %s", err)
        self.rec.disconnect()
        if self.dropped:
            log.warning(
                "rerun view: %d ticks were dropped, the view fell behind the car", self.dropped
            )

    def __enter__(self) -> RerunView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the view's thread --------------------------------------------------------------------
    def _work(self) -> None:
        """Every `batch_s`, send what the hook queued (at once while a full batch waits). The
        thread sleeps rather than wait on the queue, so the hook's put wakes no one."""
        closing = False
        while not closing:
            if self._queue.qsize() < MAX_BATCH:
                self._wake.wait(max(self.batch_s, MIN_WAIT_S))
            batch: list[TickReport] = []
            while len(batch) < MAX_BATCH:
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    break
                if item is _CLOSE:
                    closing = True
                    break
                batch.append(item)
            if not batch or self.failed:
                continue  # a failed view still drains, so a blocking hook never waits forever
            try:
                self._send(batch)
            except Exception:
                self.failed = True
                log.exception("rerun view failed; the drive goes on without it")

    def _log_styles(self) -> None:
        import rerun as rr

        lines = (
            (STEERING, "steering (+ right)", (31, 119, 180)),
            (THROTTLE, "throttle", (44, 160, 44)),
            (ODOMETER, "odometer (m)", (90, 90, 90)),
        )
        for entity, name, rgb in lines:
            self.rec.log(entity, rr.SeriesLines(names=name, colors=rgb), static=True)
        # Points: where no advice is held there is no age, and a gap shows it.
        age = rr.SeriesPoints(names="instruction age (s)", colors=(148, 103, 189), marker_sizes=1.5)
        self.rec.log(AGE, age, static=True)

    def _send(self, batch: list[TickReport]) -> None:
        import rerun as rr

        if self._t0_ns is None:
            self._t0_ns = batch[0].t_ns
        t0_ns = self._t0_ns
        times = np.array([(r.t_ns - t0_ns) / 1e9 for r in batch])
        index = [rr.TimeColumn(TIMELINE, duration=times)]
        series = (
            (STEERING, [r.decision.steering for r in batch]),
            (THROTTLE, [r.decision.throttle for r in batch]),
            (ODOMETER, [r.odometer_m for r in batch]),
        )
        for entity, values in series:
            self.rec.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=values))
        aged = [(t_s, r.instruction_age_s) for t_s, r in zip(times, batch, strict=True)]
        ages = [(t_s, age_s) for t_s, age_s in aged if age_s is not None]
        if ages:
            columns = rr.Scalars.columns(scalars=[age_s for _, age_s in ages])
            self.rec.send_columns(AGE, indexes=self._at([t for t, _ in ages]), columns=columns)
        self._send_frames(batch, times)
        self._send_status(batch, times)
        self._send_texts(batch, times)

    def _at(self, times: np.ndarray | list[float]) -> list[Any]:
        import rerun as rr

        return [rr.TimeColumn(TIMELINE, duration=np.asarray(times, dtype=np.float64))]

    def _send_frames(self, batch: list[TickReport], times: np.ndarray) -> None:
        import rerun as rr

        blobs: list[bytes] = []
        blob_times: list[float] = []
        segments: list[np.ndarray] = []
        segment_rgb: list[tuple[int, int, int]] = []
        segment_times: list[float] = []
        for report, t_s in zip(batch, times, strict=True):
            frame = report.frame
            if frame is None:
                continue
            image = frame.image_rgb
            self._image_wh = (image.shape[1], image.shape[0])
            if self.jpeg_quality > 0:
                blobs.append(self._jpeg(image))
                blob_times.append(float(t_s))
            else:
                self.rec.set_time(TIMELINE, duration=float(t_s))
                self.rec.log(CAMERA, rr.Image(image))
            point, place = _pose(frame.meta)
            if point is None:
                continue
            last = self._last_point
            if last is not None and place == self._last_place and math.dist(last, point) <= JUMP_M:
                segments.append(np.array((last, point), dtype=np.float32))
                segment_rgb.append(COMMAND_RGB[report.decision.command])
                segment_times.append(float(t_s))
            self._last_point, self._last_place = point, place
        if blobs:
            columns = rr.EncodedImage.columns(blob=blobs, media_type=["image/jpeg"] * len(blobs))
            self.rec.send_columns(CAMERA, indexes=self._at(blob_times), columns=columns)
        if segments:
            columns = rr.LineStrips2D.columns(strips=segments, colors=segment_rgb)
            self.rec.send_columns(PATH, indexes=self._at(segment_times), columns=columns)

    def _jpeg(self, image_rgb: np.ndarray) -> bytes:
        import cv2

        bgr = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR)
        ok, encoded = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            raise ValueError("a frame did not encode as JPEG")
        return encoded.tobytes()

    def _send_status(self, batch: list[TickReport], times: np.ndarray) -> None:
        """A box round the camera in the mode's colour, captioned with the status; sent when
        the caption changes (the viewer shows the latest)."""
        import rerun as rr

        if self._image_wh is None:
            return  # no frame yet: nothing to frame
        width, height = self._image_wh
        half = (width / 2, height / 2)
        changed: list[tuple[float, str, Mode]] = []
        for report, t_s in zip(batch, times, strict=True):
            status = (status_text(report), report.decision.mode, self._image_wh)
            if status != self._status:
                self._status = status
                changed.append((float(t_s), status[0], status[1]))
        if not changed:
            return
        n = len(changed)
        columns = rr.Boxes2D.columns(
            centers=[half] * n, half_sizes=[half] * n,
            labels=[text for _, text, _ in changed],
            colors=[MODE_RGB[mode] for _, _, mode in changed],
        )  # fmt: skip
        self.rec.send_columns(STATUS, indexes=self._at([t for t, _, _ in changed]), columns=columns)

    def _send_texts(self, batch: list[TickReport], times: np.ndarray) -> None:
        import rerun as rr

        mode_times: list[float] = []
        mode_texts: list[str] = []
        mode_levels: list[str] = []
        answer_times: list[float] = []
        answer_texts: list[str] = []
        for report, t_s in zip(batch, times, strict=True):
            decision = report.decision
            if decision.mode is not self._mode:
                self._mode = decision.mode
                why = f" ({', '.join(decision.stop_reasons)})" if decision.stop_reasons else ""
                mode_times.append(float(t_s))
                mode_texts.append(f"mode {decision.mode.value}{why}")
                mode_levels.append("WARN" if decision.mode is Mode.STOPPED else "INFO")
            for answer in report.answers:
                answer_times.append(float(t_s))
                answer_texts.append(answer_text(answer))
        text_log = rr.TextLog.columns
        if mode_texts:
            columns = text_log(text=mode_texts, level=mode_levels)
            self.rec.send_columns(MODE, indexes=self._at(mode_times), columns=columns)
        if answer_texts:
            columns = text_log(text=answer_texts, level=["INFO"] * len(answer_texts))
            self.rec.send_columns(ANSWERS, indexes=self._at(answer_times), columns=columns)


def _pose(meta: dict[str, Any] | None) -> tuple[tuple[float, float] | None, tuple[Any, Any]]:
    """The map point of a frame's pose (y flipped: the viewer's y points down, so the car's
    left is up on the map) and the episode it belongs to; no point without a pose."""
    if not meta or "x_m" not in meta or "y_m" not in meta:
        return None, (None, None)
    return (float(meta["x_m"]), -float(meta["y_m"])), (meta.get("scenario"), meta.get("seed"))


def _blueprint() -> Any:
    import rerun.blueprint as rrb

    whole_drive = rrb.VisibleTimeRange(
        TIMELINE,
        start=rrb.TimeRangeBoundary.infinite(),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )  # the path so far, up to the time shown
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="camera", name="camera"),
                rrb.TextLogView(contents=[f"/{ANSWERS}", f"/{MODE}"], name="advice and mode"),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="controls", name="steering / throttle"),
                rrb.Tabs(
                    rrb.TimeSeriesView(contents=f"/{AGE}", name="instruction age (s)"),
                    rrb.TimeSeriesView(contents=f"/{ODOMETER}", name="odometer (m)"),
                ),
                rrb.Spatial2DView(origin="map", name="path from above", time_ranges=whole_drive),
            ),
        ),
        rrb.TimePanel(timeline=TIMELINE),
    )
