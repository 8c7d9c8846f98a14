"""The data and video files an export appends episodes to. Each family rolls over to a new file
as LeRobot's own writer does, at its size limits, so an export opens like one LeRobot wrote."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from phone_side.lab.lerobot.layout import (
    CAMERA_KEY,
    CHUNKS_SIZE,
    DATA_PATH,
    DATA_SCHEMA,
    VIDEO_PATH,
)
from phone_side.lab.lerobot.video import VideoFile

_BYTES_PER_MB = 1024 * 1024  # a module constant so tests can make files roll over early


@dataclass
class _Shard:
    """Where the next episode goes in one family of files (the data, or one camera's videos)."""

    chunk: int = 0
    file: int = 0
    bytes: int = 0
    frames: int = 0

    def full_for(self, frames: int, limit_mb: int) -> bool:
        """LeRobot's rule: a new file when this one plus the episode's estimated size (at this
        file's bytes per frame) would reach the limit."""
        if self.frames == 0:
            return False
        estimate = self.bytes + self.bytes / self.frames * frames
        return estimate >= limit_mb * _BYTES_PER_MB

    def advance(self) -> None:
        """The next file: file-NNN counts up to chunks_size, then the chunk does."""
        self.file += 1
        if self.file == CHUNKS_SIZE:
            self.chunk, self.file = self.chunk + 1, 0
        self.bytes = self.frames = 0

    def path(self, root: Path, template: str, **keys: str) -> Path:
        """The current file's path under `root`, its folder made."""
        path = root / template.format(chunk_index=self.chunk, file_index=self.file, **keys)
        path.parent.mkdir(parents=True, exist_ok=True)
        return path


class DataFiles:
    """The data table's Parquet files: one row group per episode."""

    def __init__(self, root: Path, limit_mb: int) -> None:
        self._root, self._limit_mb = root, limit_mb
        self._shard = _Shard()
        self._writer: pq.ParquetWriter | None = None

    def write(self, columns: dict[str, np.ndarray], from_index: int) -> dict[str, Any]:
        """The episode's rows, whose `index` starts at `from_index`; returns where they went,
        as the episodes table's data/ and dataset_ columns."""
        n = len(columns["index"])
        if self._shard.full_for(n, self._limit_mb):
            self.close()
            self._shard.advance()
        table = _table(columns)
        if self._writer is None:
            path = self._shard.path(self._root, DATA_PATH)
            self._writer = pq.ParquetWriter(str(path), table.schema, compression="snappy")
        self._writer.write_table(table)
        self._shard.bytes += table.nbytes
        self._shard.frames += n
        return {
            "data/chunk_index": self._shard.chunk,
            "data/file_index": self._shard.file,
            "dataset_from_index": from_index,
            "dataset_to_index": from_index + n,
        }

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


def _table(columns: dict[str, np.ndarray]) -> pa.Table:
    """The episode's columns as a table of the data schema."""
    arrays = [
        pa.FixedSizeListArray.from_arrays(pa.array(columns["action"].ravel()), 2),
        *(pa.array(columns[name]) for name in DATA_SCHEMA.names[1:]),
    ]
    return pa.Table.from_arrays(arrays, schema=DATA_SCHEMA)


class VideoFiles:
    """The camera's mp4 files; `first` is the first one written, which info.json describes."""

    def __init__(self, root: Path, fps: int, size: tuple[int, int], limit_mb: int) -> None:
        self._root, self._fps, self._size, self._limit_mb = root, fps, size, limit_mb
        self._shard = _Shard()
        self._file: VideoFile | None = None
        self.first: Path | None = None

    def append(self, images: Iterable[np.ndarray], frames: int) -> dict[str, Any]:
        """The episode's `frames` images; returns where they went, as the episodes table's
        videos/ columns (its file and its time span in there)."""
        if self._shard.full_for(frames, self._limit_mb):
            self.close()
            self._shard.advance()
        if self._file is None:
            path = self._shard.path(self._root, VIDEO_PATH, video_key=CAMERA_KEY)
            self._file = VideoFile(path, self._fps, *self._size)
            self.first = self.first or path
        video, start = self._file, self._file.frames
        for image in images:
            video.add(image)
        self._shard.bytes, self._shard.frames = video.bytes, video.frames
        prefix = f"videos/{CAMERA_KEY}"
        return {
            f"{prefix}/chunk_index": self._shard.chunk,
            f"{prefix}/file_index": self._shard.file,
            f"{prefix}/from_timestamp": start / self._fps,
            f"{prefix}/to_timestamp": video.frames / self._fps,
        }

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def abandon(self) -> None:
        """Let go of the open file of a failed export (its folder is then removed)."""
        if self._file is not None:
            self._file.abandon()
            self._file = None
