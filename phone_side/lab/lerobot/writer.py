"""Writes a LeRobotDataset episode by episode: each route's rows, frames, statistics and
episodes-table row as it comes, the metadata at the end. Images go straight to the encoder;
only the numeric columns are kept, for the dataset's statistics."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from phone_side.car.dataset import Route, read_image_rgb
from phone_side.lab.lerobot.layout import (
    CAMERA_KEY,
    INFO_PATH,
    ROUTE_COLUMNS,
    ROUTE_PREFIX,
    STATS_PATH,
    T_NS_KEY,
    LeRobotFormatError,
    build_features,
    build_info,
    task_of,
)
from phone_side.lab.lerobot.metadata import write_card, write_episodes, write_json, write_tasks
from phone_side.lab.lerobot.shards import DataFiles, VideoFiles
from phone_side.lab.lerobot.stats import image_stats, numeric_stats, pixel_histogram
from phone_side.lab.lerobot.video import probe_video


class DatasetWriter:
    """Appends routes as episodes to the data and video files, then writes the metadata."""

    def __init__(
        self, root: Path, fps: int, size: tuple[int, int], file_mb: tuple[int, int]
    ) -> None:
        """`size` is the frames' (height, width), `file_mb` the (data, video) file limits."""
        self.root, self.fps, self.size, self.file_mb = root, fps, size, file_mb
        self.episodes: list[dict[str, Any]] = []
        self.frames = 0
        self._tasks: dict[str, int] = {}
        self._columns: dict[str, list[np.ndarray]] = {}
        self._histogram = np.zeros((3, 256), np.int64)
        self._data = DataFiles(root, file_mb[0])
        self._videos = VideoFiles(root, fps, size, file_mb[1])

    def add_route(self, route: Route, plan: np.ndarray) -> None:
        """One episode of the route's frames `plan`: its rows in the data file, its frames in
        the video, its row of the episodes table."""
        n = len(plan)
        task = task_of(route.label)
        columns = self._episode_columns(route, plan, self._tasks.setdefault(task, len(self._tasks)))
        row: dict[str, Any] = {"episode_index": len(self.episodes), "tasks": [task], "length": n}
        row.update(self._data.write(columns, self.frames))
        histogram = np.zeros((3, 256), np.int64)
        row.update(self._videos.append(self._images(route, plan, histogram), n))
        self._histogram += histogram
        for key, values in columns.items():
            self._columns.setdefault(key, []).append(values)
            row.update(_stats_columns(key, numeric_stats(values)))
        row.update(_stats_columns(CAMERA_KEY, image_stats(histogram, n)))
        row["meta/episodes/chunk_index"], row["meta/episodes/file_index"] = 0, 0
        row.update(_route_columns(route))
        self.episodes.append(row)
        self.frames += n

    def _episode_columns(
        self, route: Route, plan: np.ndarray, task_index: int
    ) -> dict[str, np.ndarray]:
        """The episode's data columns, frame i at i / fps."""
        n = len(plan)
        frame_index = np.arange(n, dtype=np.int64)
        frames = [route.frames[i] for i in plan]
        return {
            "action": np.array([(f.steering, f.throttle) for f in frames], dtype=np.float32),
            T_NS_KEY: np.array([f.t_ns for f in frames], dtype=np.int64),
            "timestamp": (frame_index / self.fps).astype(np.float32),
            "frame_index": frame_index,
            "episode_index": np.full(n, len(self.episodes), dtype=np.int64),
            "index": self.frames + frame_index,
            "task_index": np.full(n, task_index, dtype=np.int64),
        }

    def _images(
        self, route: Route, plan: np.ndarray, histogram: np.ndarray
    ) -> Iterator[np.ndarray]:
        """The plan's images, counted into `histogram`; a frame a resampled route repeats is
        read once."""
        last: tuple[int, np.ndarray] | None = None
        for i in plan:
            if last is None or last[0] != i:
                last = (int(i), self._read_frame(route.frames[i].image_path))
            histogram += pixel_histogram(last[1])
            yield last[1]

    def _read_frame(self, path: Path) -> np.ndarray:
        image = read_image_rgb(path)
        if image.shape[:2] != self.size:
            raise LeRobotFormatError(
                f"{path} is {image.shape[1]}x{image.shape[0]} (WxH), the dataset's frames are "
                f"{self.size[1]}x{self.size[0]}"
            )
        return image

    def abort(self) -> None:
        """Let go of the open files of a failed export (its folder is then removed)."""
        self._videos.abandon()
        self._data.close()

    def finish(self, title: str) -> None:
        """Close the files, then write tasks, episodes, stats, the card (titled `title`) and
        info.json last."""
        self._videos.close()
        self._data.close()
        assert self._videos.first is not None
        write_tasks(self.root, self._tasks)
        write_episodes(self.root, self.episodes)
        stats = {key: numeric_stats(np.concatenate(v)) for key, v in self._columns.items()}
        stats[CAMERA_KEY] = image_stats(self._histogram, self.frames)
        write_json(self.root / STATS_PATH, stats)
        info = build_info(
            episodes=len(self.episodes),
            frames=self.frames,
            tasks=len(self._tasks),
            fps=self.fps,
            data_file_mb=self.file_mb[0],
            video_file_mb=self.file_mb[1],
            features=build_features(*self.size, probe_video(self._videos.first)),
        )
        write_card(self.root, title, info)
        write_json(self.root / INFO_PATH, info)


def _stats_columns(key: str, stats: dict[str, Any]) -> dict[str, Any]:
    """A feature's stats as the episodes table's stats/<key>/<stat> columns."""
    return {f"stats/{key}/{k}": v for k, v in stats.items()}


def _route_columns(route: Route) -> dict[str, Any]:
    """The route's own fields as codriver/<name> columns, so an import gives them back."""
    extra = json.dumps(route.extra, sort_keys=True)
    values = (route.id, route.source, route.camera_profile, extra)
    return {ROUTE_PREFIX + name: v for name, v in zip(ROUTE_COLUMNS, values, strict=True)}
