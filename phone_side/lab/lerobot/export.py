"""Routes to LeRobotDataset v3.0 (`codriver-car export-lerobot`): checks the dataset can be one
(one image size, one rate or a given fps), writes every complete route as an episode into a
staging folder, and reports what it wrote."""

from __future__ import annotations

import logging
import re
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from phone_side.car.dataset import Route, load_dataset, read_image_rgb
from phone_side.lab.lerobot.frame_rate import frame_plan, measured_fps
from phone_side.lab.lerobot.layout import DATA_FILE_MB, VIDEO_FILE_MB, LeRobotFormatError
from phone_side.lab.lerobot.staging import refuse_existing, staging
from phone_side.lab.lerobot.writer import DatasetWriter

log = logging.getLogger(__name__)

_REPO_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*/[A-Za-z0-9][A-Za-z0-9._-]*$")


@dataclass
class ExportReport:
    out: Path
    episodes: int
    frames: int
    fps: int
    resampled: bool
    skipped_incomplete: int
    skipped_empty: int
    data_bytes: int
    video_bytes: int
    seconds: float

    def summary(self) -> str:
        timing = f"resampled to {self.fps} fps" if self.resampled else f"at {self.fps} fps"
        return (
            f"wrote {self.out}: {self.episodes} episodes, {self.frames} frames {timing}; "
            f"data {self.data_bytes / 1e6:.2f} MB, videos {self.video_bytes / 1e6:.2f} MB; "
            f"{self.skipped_incomplete} incomplete and {self.skipped_empty} empty routes "
            f"skipped; {self.seconds:.1f} s"
        )


def export_lerobot(
    dataset_dir: str | Path,
    out_dir: str | Path,
    *,
    fps: int | None = None,
    repo_id: str | None = None,
    data_file_mb: int = DATA_FILE_MB,
    video_file_mb: int = VIDEO_FILE_MB,
) -> ExportReport:
    """Write the complete routes under `dataset_dir` as a LeRobotDataset v3.0 in `out_dir`.

    Without `fps` every frame is kept at the measured median rate; with it, routes are
    resampled to that rate. `repo_id` ('owner/name') only titles the dataset card.
    """
    started = time.monotonic()
    out = Path(out_dir)
    if fps is not None and not 1 <= fps <= 1000:
        raise ValueError(f"fps must be in 1..1000, got {fps}")
    if repo_id is not None and not _REPO_ID.match(repo_id):
        raise LeRobotFormatError(f"repo id {repo_id!r} is not of the form owner/name")
    refuse_existing(out)
    dataset = load_dataset(dataset_dir)
    # A route without frames (recording started and stopped at once) is no episode.
    routes = [route for route in dataset.routes if route.frames]
    if not routes:
        raise LeRobotFormatError(f"{dataset.root}: no complete routes with frames to export")
    size = _check_image_size(routes)
    rate = fps or measured_fps(routes)
    with staging(out) as tmp:
        writer = DatasetWriter(tmp, rate, size, (data_file_mb, video_file_mb))
        _write_routes(writer, routes, fps)
        writer.finish(repo_id or Path(out).name)  # not the staging folder's name
        data_bytes, video_bytes = _folder_bytes(tmp / "data"), _folder_bytes(tmp / "videos")
    return ExportReport(
        out=out,
        episodes=len(writer.episodes),
        frames=writer.frames,
        fps=rate,
        resampled=fps is not None,
        skipped_incomplete=len(dataset.skipped_incomplete),
        skipped_empty=len(dataset.routes) - len(routes),
        data_bytes=data_bytes,
        video_bytes=video_bytes,
        seconds=time.monotonic() - started,
    )


def _write_routes(writer: DatasetWriter, routes: list[Route], fps: int | None) -> None:
    """Every route as an episode; on any failure the writer's open files are let go."""
    try:
        for route in routes:
            plan = frame_plan(route, fps)
            writer.add_route(route, plan)
            log.debug("exported %s: %d frames", route.id, len(plan))
    except BaseException:
        writer.abort()
        raise


def _check_image_size(routes: list[Route]) -> tuple[int, int]:
    """(height, width) shared by every route: one video feature has one shape. A route of
    another size than most is named."""
    sizes = {r.dir: read_image_rgb(r.frames[0].image_path).shape[:2] for r in routes}
    (common, _), *_ = Counter(sizes.values()).most_common(1)
    for route_dir, size in sizes.items():
        if size != common:
            raise LeRobotFormatError(
                f"{route_dir}: images are {size[1]}x{size[0]} (WxH), most routes' are "
                f"{common[1]}x{common[0]}; a LeRobot camera feature has one size"
            )
    return int(common[0]), int(common[1])


def _folder_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
