"""LeRobotDataset v3.x to routes (`codriver-car import-lerobot`): every episode becomes a route,
its frames looked up in the video as LeRobotDataset does, its capture times and route fields
taken from what an export kept where present. Everything is checked before a route is written.
"""

from __future__ import annotations

import json
import time
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from phone_side.car.dataset import ROUTE_ID, RouteWriter
from phone_side.lab.lerobot.layout import (
    CAMERA_KEY,
    INFO_PATH,
    NS_PER_S,
    T_NS_KEY,
    LeRobotFormatError,
    read_info,
)
from phone_side.lab.lerobot.staging import refuse_existing, staging
from phone_side.lab.lerobot.tables import Episode, episode_rows, read_data, read_episodes
from phone_side.lab.lerobot.video import FrameCursor
from shared import Command


@dataclass
class ImportReport:
    out: Path
    routes: list[str]
    frames: int
    per_label: dict[str, int]
    seconds: float

    def summary(self) -> str:
        return (
            f"wrote {self.out}: {len(self.routes)} routes ({self.per_label}), "
            f"{self.frames} frames; {self.seconds:.1f} s"
        )


def import_lerobot(
    lerobot_dir: str | Path, out_dir: str | Path, *, camera: str | None = None
) -> ImportReport:
    """Write every episode of the LeRobotDataset v3 in `lerobot_dir` as a route under `out_dir`
    (a new folder). Everything is checked (tasks, row counts, actions) before a route is written.
    """
    started = time.monotonic()
    root, out = Path(lerobot_dir), Path(out_dir)
    refuse_existing(out)
    info = read_info(root)
    camera_key = _pick_camera(info, camera, root)
    episodes = read_episodes(root, camera_key)
    data = read_data(root, info)
    columns = {e.index: _columns(data, episode_rows(data, e, root)) for e in episodes}
    used: set[str] = set()
    with staging(out) as tmp:
        for (chunk, file), in_file in _by_video_file(episodes).items():
            path = root / info["video_path"].format(
                video_key=camera_key, chunk_index=chunk, file_index=file
            )
            with closing(FrameCursor(path)) as cursor:
                for episode in in_file:
                    route_dir = tmp / _route_id(episode, used)
                    _write_route(route_dir, episode, columns[episode.index], cursor, root)
    return ImportReport(
        out=out,
        routes=sorted(used),
        frames=sum(e.length for e in episodes),
        per_label={c.value: sum(e.label is c for e in episodes) for c in Command},
        seconds=time.monotonic() - started,
    )


def _columns(data: dict[str, np.ndarray], rows: slice) -> dict[str, np.ndarray]:
    return {name: values[rows] for name, values in data.items()}


def _by_video_file(episodes: list[Episode]) -> dict[tuple[int, int], list[Episode]]:
    """The episodes of each video file in the order they play, so a file is decoded once."""
    files: dict[tuple[int, int], list[Episode]] = {}
    for episode in sorted(episodes, key=lambda e: (e.video, e.from_timestamp)):
        files.setdefault(episode.video, []).append(episode)
    return files


def _pick_camera(info: dict[str, Any], camera: str | None, root: Path) -> str:
    """The video feature that becomes the route's images: `camera`, else ours, else the only one."""
    videos = [k for k, f in info["features"].items() if f.get("dtype") == "video"]
    if camera is not None and camera not in videos:
        raise LeRobotFormatError(f"{root / INFO_PATH}: no video feature {camera!r}; has {videos}")
    if camera is not None:
        return camera
    if CAMERA_KEY in videos or len(videos) == 1:
        return CAMERA_KEY if CAMERA_KEY in videos else videos[0]
    if not videos:
        raise LeRobotFormatError(f"{root / INFO_PATH}: no video feature (image features unread)")
    raise LeRobotFormatError(f"{root / INFO_PATH}: several cameras {videos}; pick one (--camera)")


def _route_t_ns(columns: dict[str, np.ndarray]) -> np.ndarray:
    """An episode's t_ns: the exported codriver.t_ns where it still increases strictly (not
    after resampling repeated frames), else timestamps in ns, from that start if known."""
    seconds = columns["timestamp"].astype(np.float64)
    from_timestamps: np.ndarray = np.round(seconds * NS_PER_S).astype(np.int64)
    if T_NS_KEY not in columns:
        return from_timestamps
    kept: np.ndarray = columns[T_NS_KEY].astype(np.int64)
    if len(kept) < 2 or bool(np.all(np.diff(kept) > 0)):
        return kept
    shifted: np.ndarray = from_timestamps + (kept[0] - from_timestamps[0])
    return shifted


def _route_id(episode: Episode, used: set[str]) -> str:
    """The exported route id when it is one and still free, else episode_NNNNNN."""
    candidate = str(episode.meta.get("route_id") or "")
    if not ROUTE_ID.match(candidate) or candidate in used:
        candidate = f"episode_{episode.index:06d}"
    used.add(candidate)
    return candidate


def _route_meta(episode: Episode, root: Path) -> tuple[str, str, dict[str, Any]]:
    """(source, camera_profile, extra): those exported, else where the route came from."""
    meta = episode.meta
    try:
        extra = json.loads(meta["extra"]) if meta.get("extra") else None
    except json.JSONDecodeError:
        extra = None
    if not isinstance(extra, dict):
        extra = {"lerobot_dataset": str(root), "episode_index": episode.index}
    return str(meta.get("source") or "lerobot"), str(meta.get("camera_profile") or "resize"), extra


def _write_route(
    route_dir: Path,
    episode: Episode,
    columns: dict[str, np.ndarray],
    cursor: FrameCursor,
    root: Path,
) -> None:
    """One episode as one route: each row's frame from the video at from_timestamp + timestamp,
    as LeRobotDataset looks it up."""
    source, camera_profile, extra = _route_meta(episode, root)
    t_ns = _route_t_ns(columns)
    timestamps = columns["timestamp"].astype(np.float64)
    actions = columns["action"]
    with RouteWriter(
        route_dir.parent,
        route_dir.name,
        label=episode.label,
        source=source,
        camera_profile=camera_profile,
        extra=extra,
        jpeg_quality=95,
    ) as writer:
        for i in range(episode.length):
            image = cursor.at(episode.from_timestamp + float(timestamps[i]))
            writer.add(image, int(t_ns[i]), float(actions[i, 0]), float(actions[i, 1]))
